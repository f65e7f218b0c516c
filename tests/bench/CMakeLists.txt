# Google Benchmark programs (not run by ctest): every bench_<name>.cpp becomes kg_bench_<name>.
find_package(benchmark REQUIRED)
find_package(nanoflann REQUIRED)  # bench_data compares it with data::knn
file(GLOB benches CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(b ${benches})
  get_filename_component(stem ${b} NAME_WE)
  string(REGEX REPLACE "^bench_" "" name ${stem})
  add_executable(kg_bench_${name} ${b})
  target_link_libraries(kg_bench_${name} PRIVATE kg_data kg_gemm_candidates benchmark::benchmark nanoflann::nanoflann)
  # Every library that exists, so any bench can measure any layer (tests/ is configured last).
  foreach(lib kg_synth kg_train kg_eval)
    if(TARGET ${lib})
      target_link_libraries(kg_bench_${name} PRIVATE ${lib})
    endif()
  endforeach()
  set_target_properties(kg_bench_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endforeach()
