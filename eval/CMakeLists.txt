# kg_eval: ADD / ADD-S / AUC, BOP CSV, reports, overlays, inference runner; kgpose_eval, kgpose_infer.
# Imported targets are directory-scoped, so the packages kg_eval names itself are found here again.
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nanoflann REQUIRED)
kg_glob_sources(KG_EVAL_SRCS ${CMAKE_CURRENT_SOURCE_DIR})
if(KG_EVAL_SRCS)
  add_library(kg_eval STATIC ${KG_EVAL_SRCS})
  target_link_libraries(kg_eval PUBLIC kg_model nlohmann_json::nlohmann_json nanoflann::nanoflann)
  kg_add_mains(${CMAKE_CURRENT_SOURCE_DIR} kg_eval CLI11::CLI11)
endif()
