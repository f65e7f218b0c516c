# kg_data: YCB-Video reader, preprocessing, neighbour tables, loader; data/synth/: the synthetic scene
# generator and keypoint tools. Programs: data/<name>_main.cpp -> kgpose_<name>.
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
# Debian 12's OpenImageIOConfig.cmake references tool binaries and Python bindings that libopenimageio-dev
# does not install, so it fails; its pkg-config file is correct (docs/decisions.md).
pkg_check_modules(OIIO REQUIRED IMPORTED_TARGET OpenImageIO)
find_package(assimp REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET matio)

kg_glob_sources(KG_DATA_SRCS ${CMAKE_CURRENT_SOURCE_DIR})
add_library(kg_data STATIC ${KG_DATA_SRCS})
target_link_libraries(kg_data PUBLIC kg_core Eigen3::Eigen ${OpenCV_LIBS} PkgConfig::OIIO
  assimp::assimp PkgConfig::MATIO nlohmann_json::nlohmann_json)
target_include_directories(kg_data PUBLIC ${OpenCV_INCLUDE_DIRS})
kg_add_mains(${CMAKE_CURRENT_SOURCE_DIR} kg_data CLI11::CLI11)
add_subdirectory(synth)
