# kg_train: losses, AdamW, one-cycle, YAML config, checkpoints, logging, trainer; kgpose_train.
find_package(yaml-cpp REQUIRED)
kg_glob_sources(KG_TRAIN_SRCS ${CMAKE_CURRENT_SOURCE_DIR})
if(KG_TRAIN_SRCS)
  add_library(kg_train STATIC ${KG_TRAIN_SRCS})
  target_link_libraries(kg_train PUBLIC kg_nn kg_data yaml-cpp)
  kg_add_mains(${CMAKE_CURRENT_SOURCE_DIR} kg_train CLI11::CLI11)
endif()
