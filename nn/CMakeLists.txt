# kg_nn: modules, layers, initialisers and the KGpose network (nn/kgpose/).
kg_glob_sources(KG_NN_SRCS ${CMAKE_CURRENT_SOURCE_DIR})
if(KG_NN_SRCS)
  add_library(kg_nn STATIC ${KG_NN_SRCS})
  # Eigen: the SVD of the keypoint pose solver (nn/kgpose/keypoint_fit.cpp).
  find_package(Eigen3 3.4 REQUIRED NO_MODULE)
  target_link_libraries(kg_nn PUBLIC kg_core PRIVATE Eigen3::Eigen)
else()
  add_library(kg_nn INTERFACE)
  target_link_libraries(kg_nn INTERFACE kg_core)
endif()
