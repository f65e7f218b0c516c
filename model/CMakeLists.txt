# kg_model: what training and evaluation share — the YAML config schema, building the network from a config,
# checkpoint directories, batches as tensors and BatchNorm recalibration. kg_train and kg_eval both sit on it.
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json REQUIRED)
kg_glob_sources(KG_MODEL_SRCS ${CMAKE_CURRENT_SOURCE_DIR})
add_library(kg_model STATIC ${KG_MODEL_SRCS})
target_link_libraries(kg_model PUBLIC kg_nn kg_data yaml-cpp nlohmann_json::nlohmann_json)
# The version recorded in checkpoints (state.json "kgpose_version").
target_compile_definitions(kg_model PRIVATE KG_VERSION_STRING="${PROJECT_VERSION}")
