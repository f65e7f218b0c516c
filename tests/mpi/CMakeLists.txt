# Multi-rank tests of train/distributed*: one GoogleTest program (its own main, which joins the MPI group)
# run by ctest under mpirun with 2 and with 3 ranks. Added by tests/CMakeLists.txt only when kg_train was
# built with MPI (KG_MPI_ENABLED, set in train/CMakeLists.txt).
set(MPI_CXX_SKIP_MPICXX TRUE)
find_package(MPI REQUIRED COMPONENTS CXX)
file(GLOB srcs CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp")
add_executable(kg_mpi_tests ${srcs} mpi_test_main.cpp)
target_include_directories(kg_mpi_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
# kg_synth: the trainer tests generate the tiny synthetic dataset (tests/tiny_synth_dataset.h).
target_link_libraries(kg_mpi_tests PRIVATE kg_train kg_synth MPI::MPI_CXX GTest::gtest)
target_compile_definitions(kg_mpi_tests PRIVATE
  KG_SOURCE_DIR="${PROJECT_SOURCE_DIR}" KG_FIXTURE_DIR="${PROJECT_SOURCE_DIR}/tests/fixtures"
  KG_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
# Open MPI refuses to run as root unless told (CI containers run as root); one compute thread per rank so
# that 2-3 ranks share the 2 cores without oversubscribing OpenMP too.
set(kg_mpi_test_env "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMP_NUM_THREADS=1")
foreach(np 2 3)
  add_test(NAME mpi.ranks${np}
    COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} ${np} --oversubscribe ${MPIEXEC_PREFLAGS}
            $<TARGET_FILE:kg_mpi_tests> ${MPIEXEC_POSTFLAGS})
  set_tests_properties(mpi.ranks${np} PROPERTIES ENVIRONMENT "${kg_mpi_test_env}" TIMEOUT 300 PROCESSORS 2)
endforeach()
# Timings (not a test): mpirun -np 2 --oversubscribe <build>/tests/mpi/kg_bench_mpi
add_executable(kg_bench_mpi bench_mpi.cpp)
target_link_libraries(kg_bench_mpi PRIVATE kg_train MPI::MPI_CXX)
