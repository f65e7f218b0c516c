# kgpose: KGpose RGB-D 6D pose estimation on a tensor library of its own.
cmake_minimum_required(VERSION 3.25)
project(kgpose VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()
# -O2 -g; never -ffast-math (see docs/decisions.md). NDEBUG stays off in RelWithDebInfo so asserts in
# kernels keep guarding preconditions; the hot loops do not assert.
set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O2 -g")

option(KG_BUILD_TESTS "Build the GoogleTest suite" ON)
option(KG_BUILD_BENCH "Build the Google Benchmark programs in tests/bench" ON)
option(KG_ENABLE_AVX2 "Compile the AVX2+FMA kernels (chosen at run time)" ON)
option(KG_ENABLE_AVX512 "Compile the AVX-512 kernels (chosen at run time)" ON)
option(KG_NATIVE "Compile everything with -march=native (binaries will not move between hosts)" OFF)
option(KG_WERROR "Treat warnings as errors" OFF)
option(KG_SANITIZE "Build with address and undefined-behaviour sanitizers" OFF)
option(KG_FUZZ "Build the libFuzzer targets of fuzz/ (clang; scripts/fuzz.sh)" OFF)
option(KG_PYTHON "Build the Python module kgpose (pybind11; every library then compiled position-independent)" ON)

add_compile_options(-Wall -Wextra)
if(KG_WERROR)
  add_compile_options(-Werror)
endif()
if(KG_NATIVE)
  add_compile_options(-march=native)
endif()
if(KG_SANITIZE)
  # Every report stops the program: a test or a fuzz run cannot pass with an undefined-behaviour report.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined -fno-sanitize-recover=all)
endif()
if(KG_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "KG_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++-14")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)  # coverage instrumentation of every library
endif()

find_package(OpenMP REQUIRED)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)

include(cmake/kg_helpers.cmake)

if(KG_PYTHON)
  set(CMAKE_POSITION_INDEPENDENT_CODE ON)  # the static libraries are linked into the module's shared object
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    add_compile_options(-fno-semantic-interposition)  # keeps direct calls and inlining of global functions
  endif()
endif()
add_subdirectory(core)
add_subdirectory(nn)
add_subdirectory(data)
add_subdirectory(model)
add_subdirectory(train)
add_subdirectory(eval)
# train and eval are siblings (docs/architecture.md): the evaluation library must not link the trainer.
get_target_property(kg_eval_links kg_eval LINK_LIBRARIES)
if("kg_train" IN_LIST kg_eval_links)
  message(FATAL_ERROR "kg_eval links kg_train: move what both need into kg_model (model/)")
endif()
if(TARGET kg_eval)
  add_subdirectory(fuzz)
endif()
if(KG_PYTHON AND TARGET kg_eval)
  add_subdirectory(python)
endif()

if(KG_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
