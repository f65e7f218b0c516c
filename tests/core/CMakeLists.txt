add_subdirectory(kernels)
kg_add_test_dir(kg_core_tests kg_core)
