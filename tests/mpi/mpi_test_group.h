// The MPI group shared by every test of kg_mpi_tests (created in mpi_test_main.cpp before the tests run).
#pragma once

#include "train/distributed.h"

namespace kg::test {

/// The program's process group (MPI can be initialised once per process).
train::Distributed& mpi_group();

}  // namespace kg::test
