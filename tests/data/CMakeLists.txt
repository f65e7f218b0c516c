if(TARGET kg_synth)
  add_subdirectory(synth)
endif()
kg_add_test_dir(kg_data_tests kg_data)
