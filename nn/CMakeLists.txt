# kg_nn: modules, layers, initialisers and the KGpose network (nn/kgpose/).
kg_glob_sources(KG_NN_SRCS ${CMAKE_CURRENT_SOURCE_DIR})
if(KG_NN_SRCS)
  add_library(kg_nn STATIC ${KG_NN_SRCS})
  target_link_libraries(kg_nn PUBLIC kg_core)
else()
  add_library(kg_nn INTERFACE)
  target_link_libraries(kg_nn INTERFACE kg_core)
endif()
