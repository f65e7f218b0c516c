kg_add_test_dir(kg_eval_tests kg_eval)
# The model tests (test_model_predict.cpp, test_infer.cpp) build their dataset with kg_synth and run the
# kgpose_eval / kgpose_infer programs.
if(TARGET kg_eval_tests)
  target_link_libraries(kg_eval_tests PRIVATE kg_synth)
  foreach(p kgpose_eval kgpose_infer)
    if(TARGET ${p})
      add_dependencies(kg_eval_tests ${p})
    endif()
  endforeach()
endif()
