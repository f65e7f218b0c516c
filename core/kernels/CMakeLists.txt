# Kernels: ref/ (scalar, the specification) builds everywhere; avx2/ and avx512/ files alone get ISA flags,
# and are compiled only when the options are on. The ISA actually used is chosen at run time (dispatch.cpp).
# Source properties are directory-scoped and kg_core is defined in core/, hence TARGET_DIRECTORY.
# -ffp-contract=off: only the explicit FMA intrinsics fuse, so exact ops match the ref bit for bit.
file(GLOB KG_KERNEL_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp ${CMAKE_CURRENT_SOURCE_DIR}/ref/*.cpp)
target_sources(kg_core PRIVATE ${KG_KERNEL_SRCS})
if(KG_ENABLE_AVX2)
  file(GLOB KG_AVX2_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/avx2/*.cpp)
  set_source_files_properties(${KG_AVX2_SRCS} TARGET_DIRECTORY kg_core PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma;-mf16c;-ffp-contract=off")
  target_sources(kg_core PRIVATE ${KG_AVX2_SRCS})
  target_compile_definitions(kg_core PRIVATE KG_HAVE_AVX2_KERNELS=1)
endif()
if(KG_ENABLE_AVX512)
  file(GLOB KG_AVX512_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/avx512/*.cpp)
  set_source_files_properties(${KG_AVX512_SRCS} TARGET_DIRECTORY kg_core PROPERTIES COMPILE_OPTIONS
    "-mavx512f;-mavx512bw;-mavx512dq;-mavx512vl;-mavx2;-mfma;-mf16c;-ffp-contract=off")
  target_sources(kg_core PRIVATE ${KG_AVX512_SRCS})
  target_compile_definitions(kg_core PRIVATE KG_HAVE_AVX512_KERNELS=1)
endif()
