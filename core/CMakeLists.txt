# kg_core: tensors, autograd, ops, kernels (dispatched at run time), threads, safetensors.
kg_glob_sources(KG_CORE_SRCS ${CMAKE_CURRENT_SOURCE_DIR})
add_library(kg_core STATIC ${KG_CORE_SRCS})
target_include_directories(kg_core PUBLIC ${PROJECT_SOURCE_DIR})
find_package(nlohmann_json REQUIRED)
target_link_libraries(kg_core PUBLIC OpenMP::OpenMP_CXX Threads::Threads PRIVATE nlohmann_json::nlohmann_json)
add_subdirectory(kernels)
