kg_add_test_dir(kg_train_tests kg_train)
# The trainer tests build their dataset with kg_synth, validate with kg_eval and run the kgpose_train program.
if(TARGET kg_train_tests)
  target_link_libraries(kg_train_tests PRIVATE kg_synth kg_eval)
  if(TARGET kgpose_train)
    add_dependencies(kg_train_tests kgpose_train)
  endif()
  # The PyTorch parity test runs kgpose_reference_dump.
  if(TARGET kgpose_reference_dump)
    add_dependencies(kg_train_tests kgpose_reference_dump)
  endif()
  # The SIGKILL fault test (half a minute or more of kgpose_train runs) is a program of its own, kg_train_fault_tests:
  # it builds without the other trainer tests and runs apart from the quick ones.
  set(fault_tests ${CMAKE_CURRENT_SOURCE_DIR}/test_sigkill_resume.cpp)
  get_target_property(train_test_srcs kg_train_tests SOURCES)
  list(REMOVE_ITEM train_test_srcs ${fault_tests})
  set_target_properties(kg_train_tests PROPERTIES SOURCES "${train_test_srcs}")
  add_executable(kg_train_fault_tests ${fault_tests})
  target_include_directories(kg_train_fault_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  target_link_libraries(kg_train_fault_tests PRIVATE kg_train kg_synth GTest::gtest GTest::gtest_main)
  target_compile_definitions(kg_train_fault_tests PRIVATE
    KG_SOURCE_DIR="${PROJECT_SOURCE_DIR}" KG_FIXTURE_DIR="${PROJECT_SOURCE_DIR}/tests/fixtures"
    KG_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
  if(TARGET kgpose_train)
    add_dependencies(kg_train_fault_tests kgpose_train)
  endif()
  gtest_discover_tests(kg_train_fault_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endif()
