kg_add_test_dir(kg_nn_tests kg_nn)
