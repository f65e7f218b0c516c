# Helpers shared by the per-directory CMakeLists.
#
# kg_add_library(NAME DIR ...): a static library from every .cpp below DIR except *_main.cpp files and
# files under core/kernels (added by core/kernels/CMakeLists.txt with per-file ISA flags) and data/synth
# (its own library, kg_synth).
# Files are globbed with CONFIGURE_DEPENDS so that adding a source file needs no CMake edit (docs/decisions.md).
function(kg_glob_sources out dir)
  file(GLOB_RECURSE srcs CONFIGURE_DEPENDS "${dir}/*.cpp")
  list(FILTER srcs EXCLUDE REGEX "_main\\.cpp$")
  list(FILTER srcs EXCLUDE REGEX "/core/kernels/")
  list(FILTER srcs EXCLUDE REGEX "/data/synth/")
  set(${out} ${srcs} PARENT_SCOPE)
endfunction()

# kg_add_mains(DIR LIBS...): every DIR/<name>_main.cpp becomes the program kgpose_<name>.
function(kg_add_mains dir)
  file(GLOB mains CONFIGURE_DEPENDS "${dir}/*_main.cpp")
  foreach(m ${mains})
    get_filename_component(stem ${m} NAME_WE)
    string(REGEX REPLACE "_main$" "" name ${stem})
    add_executable(kgpose_${name} ${m})
    target_link_libraries(kgpose_${name} PRIVATE ${ARGN})
    set_target_properties(kgpose_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
  endforeach()
endfunction()

# kg_add_test_dir(NAME LIBS...): one GoogleTest program from every test_*.cpp in the current folder.
function(kg_add_test_dir name)
  file(GLOB srcs CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp")
  if(NOT srcs)
    return()
  endif()
  add_executable(${name} ${srcs})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    KG_SOURCE_DIR="${PROJECT_SOURCE_DIR}" KG_FIXTURE_DIR="${PROJECT_SOURCE_DIR}/tests/fixtures"
    KG_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()
