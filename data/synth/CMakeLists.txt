# kg_synth: procedural YCB objects, z-buffer rasteriser, scene generator, SIFT-FPS keypoints.
# Programs: data/synth/<name>_main.cpp -> kgpose_<name> (kgpose_synth, kgpose_keypoints).
file(GLOB KG_SYNTH_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER KG_SYNTH_SRCS EXCLUDE REGEX "_main\\.cpp$")
if(KG_SYNTH_SRCS)
  add_library(kg_synth STATIC ${KG_SYNTH_SRCS})
  target_link_libraries(kg_synth PUBLIC kg_data)
  kg_add_mains(${CMAKE_CURRENT_SOURCE_DIR} kg_synth CLI11::CLI11)
endif()
