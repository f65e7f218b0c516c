# Tests mirror the source tree; each folder's test_*.cpp files form one GoogleTest program.
find_package(GTest REQUIRED)
include(GoogleTest)
add_subdirectory(kernel_candidates)
add_subdirectory(core)
add_subdirectory(nn)
add_subdirectory(data)
add_subdirectory(model)
if(TARGET kg_train)
  add_subdirectory(train)
endif()
if(KG_MPI_ENABLED AND TARGET kg_train)  # multi-rank tests under mpirun (train/CMakeLists.txt finds MPI)
  add_subdirectory(mpi)
endif()
if(TARGET kg_eval)
  add_subdirectory(eval)
endif()
if(KG_BUILD_BENCH)
  add_subdirectory(bench)
endif()
# The include order of the layers (docs/architecture.md), and that the check rejects a tree that breaks it.
add_test(NAME LayeringCheck COMMAND ${CMAKE_COMMAND} -DROOT=${CMAKE_SOURCE_DIR} -P ${CMAKE_SOURCE_DIR}/cmake/check_layers.cmake)
add_test(NAME LayeringCheckRejectsViolation
         COMMAND ${CMAKE_COMMAND} -DROOT=${CMAKE_CURRENT_SOURCE_DIR}/fixtures/layering_bad
                 -P ${CMAKE_SOURCE_DIR}/cmake/check_layers.cmake)
set_tests_properties(LayeringCheckRejectsViolation PROPERTIES
  PASS_REGULAR_EXPRESSION "core/bad.h: #include \"train/trainer.h\".*eval/bad.cpp: #include \"train/trainer.h\"")
# The parsers' fuzz targets replayed over generated seeds and mutations of them (scripts/fuzz.sh --smoke).
if(TARGET kg_fuzz_input)
  add_test(NAME FuzzSmoke COMMAND bash ${CMAKE_SOURCE_DIR}/scripts/fuzz.sh --smoke ${CMAKE_BINARY_DIR})
endif()
# kgpose_synth --format bop read by an outside reader (Debian's python3 with json, PIL and numpy) as BOP
# specifies the layout.
find_program(KG_SYSTEM_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(KG_SYSTEM_PYTHON AND TARGET kgpose_synth)
  add_test(NAME BopLayoutOutsideReader
           COMMAND sh -c "rm -rf \"$1\" && \"$2\" --out \"$1\" --format bop --sequences 4 --frames 2 --width 160 --height 120 --classes 1,2,10,13,16 --objects-per-frame 3 --val-sequences 1 --threads 2 --quiet && \"$3\" \"$4\" \"$1\""
                   sh ${CMAKE_BINARY_DIR}/bop_outside_reader $<TARGET_FILE:kgpose_synth> ${KG_SYSTEM_PYTHON}
                   ${CMAKE_CURRENT_SOURCE_DIR}/python/check_bop_layout.py)
  set_tests_properties(BopLayoutOutsideReader PROPERTIES PASS_REGULAR_EXPRESSION "read as BOP specifies")
endif()
# The Python module under the interpreter it was built for: predict on a frame, evaluate a CSV, errors.
if(KG_PYTHON_MODULE_BUILT)
  add_test(NAME PythonModule COMMAND ${KG_PYTHON_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/python/test_kgpose.py
                                     ${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR})
  set_tests_properties(PythonModule PROPERTIES TIMEOUT 600)
endif()
