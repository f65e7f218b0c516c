# kg_train: losses, AdamW, one-cycle, YAML config, checkpoints, logging, trainer; kgpose_train.
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
kg_glob_sources(KG_TRAIN_SRCS ${CMAKE_CURRENT_SOURCE_DIR})
if(KG_TRAIN_SRCS)
  add_library(kg_train STATIC ${KG_TRAIN_SRCS})
  target_link_libraries(kg_train PUBLIC kg_nn kg_data yaml-cpp nlohmann_json::nlohmann_json)
  # The version recorded in checkpoints (state.json "kgpose_version").
  target_compile_definitions(kg_train PRIVATE KG_VERSION_STRING="${PROJECT_VERSION}")
  # The fused AdamW loop vectorises only when sqrt need not set errno (v >= 0 always, so nothing changes) and the
  # cost model may version the loop; results are identical to the scalar loop (no FMA contraction, no fast-math).
  set_source_files_properties(adamw.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-fvect-cost-model=dynamic")
  kg_add_mains(${CMAKE_CURRENT_SOURCE_DIR} kg_train CLI11::CLI11)
endif()
