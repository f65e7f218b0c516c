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
endif()
