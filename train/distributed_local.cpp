// Distributed without MPI (KG_WITH_MPI off or Open MPI not found): a group of one process. Every collective
// is the identity on its buffer; arguments are still checked so that code tested here fails the same way
// under MPI. Compiled instead of distributed_mpi.cpp (train/CMakeLists.txt).
#include <cstdlib>
#include <set>

#include "train/distributed.h"

namespace kg::train {

struct Distributed::Impl {
  Handle next_handle = 1;
  std::set<Handle> pending;
};

namespace {
void check_count(int64_t n, const char* what) {
  KG_CHECK(n >= 0, "Distributed::", what, ": negative count ", n);
}
}  // namespace

Distributed::Distributed(int& argc, char**& argv) { init(&argc, &argv); }
Distributed::Distributed() { init(nullptr, nullptr); }
Distributed::~Distributed() = default;

void Distributed::init(int*, char***) {
  impl_ = std::make_unique<Impl>();
  rank_ = 0;
  world_size_ = 1;
}

bool Distributed::compiled_with_mpi() { return false; }

std::string Distributed::description() const { return "local (built without MPI), rank 0 of 1"; }

void Distributed::barrier() const {}

void Distributed::idle_barrier(int poll_ms) const {
  KG_CHECK(poll_ms >= 0, "Distributed::idle_barrier: negative poll interval ", poll_ms);
}

void Distributed::abort(int code) const { std::exit(code); }

void Distributed::broadcast_bytes(void*, int64_t bytes, int root) const {
  check_count(bytes, "broadcast_bytes");
  KG_CHECK(root == 0, "Distributed::broadcast_bytes: root ", root, " outside [0, 1)");
}

void Distributed::all_reduce_sum(float*, int64_t n) const { check_count(n, "all_reduce_sum"); }
void Distributed::all_reduce_sum(double*, int64_t n) const { check_count(n, "all_reduce_sum"); }
void Distributed::all_reduce_sum(int64_t*, int64_t n) const { check_count(n, "all_reduce_sum"); }
void Distributed::all_reduce_max(double*, int64_t n) const { check_count(n, "all_reduce_max"); }
void Distributed::all_reduce_min(double*, int64_t n) const { check_count(n, "all_reduce_min"); }

Distributed::Handle Distributed::start_all_reduce_sum(float*, int64_t n) const {
  check_count(n, "start_all_reduce_sum");
  const Handle h = impl_->next_handle++;
  impl_->pending.insert(h);
  return h;
}

Distributed::Handle Distributed::start_all_reduce_sum(double*, int64_t n) const {
  check_count(n, "start_all_reduce_sum");
  const Handle h = impl_->next_handle++;
  impl_->pending.insert(h);
  return h;
}

void Distributed::wait(Handle handle) const {
  KG_CHECK(impl_->pending.erase(handle) == 1, "Distributed::wait: unknown or already completed handle ",
           handle);
}

}  // namespace kg::train
