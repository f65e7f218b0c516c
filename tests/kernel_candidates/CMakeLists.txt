# kg_gemm_candidates: the alternative AVX-512 GEMM tiles of the micro-kernel benchmark and of one kernel test.
add_library(kg_gemm_candidates STATIC gemm_candidates_avx512.cpp)
target_include_directories(kg_gemm_candidates PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(kg_gemm_candidates PUBLIC kg_core)
if(KG_ENABLE_AVX512)
  set_source_files_properties(gemm_candidates_avx512.cpp PROPERTIES COMPILE_OPTIONS
    "-mavx512f;-mavx512bw;-mavx512dq;-mavx512vl;-mavx2;-mfma;-mf16c;-ffp-contract=off")
endif()
