// Distributed over MPI (Open MPI): collectives on a duplicate of MPI_COMM_WORLD, so that other MPI users in
// the process cannot interleave with ours, with MPI errors returned (not fatal) and turned into kg::Error.
// Compiled instead of distributed_local.cpp when KG_WITH_MPI is on (train/CMakeLists.txt).
//
// A process that no MPI launcher started (none of the launchers' environment variables below is set) and in
// which MPI is not initialised yet does not initialise it: it is a group of one with comm == MPI_COMM_NULL,
// and every collective is the identity, as in distributed_local.cpp. Open MPI's singleton start (it spawns a
// daemon) costs seconds, which every plain `kgpose_train` run, `--help` included, would otherwise pay.
#include <mpi.h>

#include <algorithm>
#include <chrono>
#include <climits>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <thread>
#include <unordered_map>
#include <vector>

#include "train/distributed.h"

namespace kg::train {

namespace {
using PendingMap = std::unordered_map<Distributed::Handle, std::vector<MPI_Request>>;
}  // namespace

struct Distributed::Impl {
  MPI_Comm comm = MPI_COMM_NULL;  // MPI_COMM_NULL: not started by a launcher, a group of one without MPI
  bool owns_mpi = false;          // we called MPI_Init_thread, so we finalise
  Handle next_handle = 1;
  PendingMap pending;
};

namespace {

// MPI counts are int; larger buffers go in pieces of this many elements.
constexpr int64_t kMaxCount = int64_t{1} << 30;

void check_mpi(int rc, const char* what) {
  if (rc == MPI_SUCCESS) return;
  char msg[MPI_MAX_ERROR_STRING];
  int len = 0;
  MPI_Error_string(rc, msg, &len);
  KG_FAIL("MPI ", what, " failed: ", std::string(msg, static_cast<size_t>(len)));
}

void check_count(int64_t n, const char* what) {
  KG_CHECK(n >= 0, "Distributed::", what, ": negative count ", n);
}

template <class T>
MPI_Datatype mpi_type();
template <>
MPI_Datatype mpi_type<float>() {
  return MPI_FLOAT;
}
template <>
MPI_Datatype mpi_type<double>() {
  return MPI_DOUBLE;
}
template <>
MPI_Datatype mpi_type<int64_t>() {
  return MPI_INT64_T;
}

// Whether an MPI launcher started this process (Open MPI's mpirun, PMIx launchers such as srun --mpi=pmix,
// MPICH's hydra / PMI-2).
bool started_by_launcher() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"})
    if (std::getenv(v) != nullptr) return true;
  return false;
}

template <class T>
void all_reduce(MPI_Comm comm, T* data, int64_t n, MPI_Op op, const char* what) {
  check_count(n, what);
  if (comm == MPI_COMM_NULL) return;
  for (int64_t i = 0; i < n; i += kMaxCount) {
    const int c = static_cast<int>(std::min(kMaxCount, n - i));
    check_mpi(MPI_Allreduce(MPI_IN_PLACE, data + i, c, mpi_type<T>(), op, comm), what);
  }
}

template <class T>
Distributed::Handle start_reduce(MPI_Comm comm, Distributed::Handle& next, PendingMap& pending, T* data,
                                 int64_t n) {
  check_count(n, "start_all_reduce_sum");
  std::vector<MPI_Request> reqs;
  for (int64_t i = 0; comm != MPI_COMM_NULL && i < n; i += kMaxCount) {
    const int c = static_cast<int>(std::min(kMaxCount, n - i));
    MPI_Request r = MPI_REQUEST_NULL;
    check_mpi(MPI_Iallreduce(MPI_IN_PLACE, data + i, c, mpi_type<T>(), MPI_SUM, comm, &r), "Iallreduce");
    reqs.push_back(r);
  }
  const Distributed::Handle h = next++;
  pending.emplace(h, std::move(reqs));
  return h;
}

}  // namespace

Distributed::Distributed(int& argc, char**& argv) { init(&argc, &argv); }
Distributed::Distributed() { init(nullptr, nullptr); }

void Distributed::init(int* argc, char*** argv) {
  impl_ = std::make_unique<Impl>();
  int finalized = 0;
  MPI_Finalized(&finalized);
  KG_CHECK(!finalized,
           "Distributed: MPI was already finalised in this process (one Distributed per process)");
  int initialized = 0;
  MPI_Initialized(&initialized);
  if (!initialized && !started_by_launcher()) return;  // a group of one (see the file comment)
  if (!initialized) {
    int provided = 0;
    // FUNNELED: only the main thread calls MPI; OpenMP and loader threads never do.
    KG_CHECK(MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided) == MPI_SUCCESS,
             "Distributed: MPI_Init_thread failed (is the program started by mpirun of the same MPI?)");
    impl_->owns_mpi = true;
  }
  MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
  check_mpi(MPI_Comm_dup(MPI_COMM_WORLD, &impl_->comm), "Comm_dup");
  MPI_Comm_set_errhandler(impl_->comm, MPI_ERRORS_RETURN);
  check_mpi(MPI_Comm_rank(impl_->comm, &rank_), "Comm_rank");
  check_mpi(MPI_Comm_size(impl_->comm, &world_size_), "Comm_size");
}

Distributed::~Distributed() {
  if (!impl_) return;
  if (impl_->comm == MPI_COMM_NULL) return;  // MPI was not used
  if (std::uncaught_exceptions() > 0 && world_size_ > 1) {
    std::fprintf(stderr, "kgpose: rank %d of %d: an error ends this process; aborting the whole MPI job\n",
                 rank_, world_size_);
    std::fflush(stderr);
    MPI_Abort(impl_->comm, 1);
  }
  for (auto& [h, reqs] : impl_->pending)
    MPI_Waitall(static_cast<int>(reqs.size()), reqs.data(), MPI_STATUSES_IGNORE);
  impl_->pending.clear();
  if (impl_->comm != MPI_COMM_NULL) MPI_Comm_free(&impl_->comm);
  if (impl_->owns_mpi) MPI_Finalize();
}

bool Distributed::compiled_with_mpi() { return true; }

std::string Distributed::description() const {
  char lib[MPI_MAX_LIBRARY_VERSION_STRING];
  int len = 0;
  MPI_Get_library_version(lib, &len);
  std::string name(lib, static_cast<size_t>(len));
  name = name.substr(0, std::min(name.find(','), name.find('\n')));
  if (impl_->comm == MPI_COMM_NULL) name += "; not started by mpirun: one process";
  return str("mpi (", name, "), rank ", rank_, " of ", world_size_);
}

void Distributed::barrier() const {
  if (impl_->comm != MPI_COMM_NULL) check_mpi(MPI_Barrier(impl_->comm), "Barrier");
}

void Distributed::idle_barrier(int poll_ms) const {
  KG_CHECK(poll_ms >= 0, "Distributed::idle_barrier: negative poll interval ", poll_ms);
  if (impl_->comm == MPI_COMM_NULL) return;
  MPI_Request req = MPI_REQUEST_NULL;
  check_mpi(MPI_Ibarrier(impl_->comm, &req), "Ibarrier");
  int done = 0;
  while (true) {
    check_mpi(MPI_Test(&req, &done, MPI_STATUS_IGNORE), "Test");
    if (done) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(poll_ms));
  }
}

void Distributed::abort(int code) const {
  std::fflush(stdout);
  std::fflush(stderr);
  if (impl_->comm != MPI_COMM_NULL) MPI_Abort(impl_->comm, code);
  std::exit(code);  // MPI_Abort does not return; this keeps [[noreturn]] honest
}

void Distributed::broadcast_bytes(void* data, int64_t bytes, int root) const {
  check_count(bytes, "broadcast_bytes");
  KG_CHECK(root >= 0 && root < world_size_, "Distributed::broadcast_bytes: root ", root, " outside [0, ",
           world_size_, ")");
  char* p = static_cast<char*>(data);
  for (int64_t i = 0; impl_->comm != MPI_COMM_NULL && i < bytes; i += kMaxCount) {
    const int c = static_cast<int>(std::min(kMaxCount, bytes - i));
    check_mpi(MPI_Bcast(p + i, c, MPI_BYTE, root, impl_->comm), "Bcast");
  }
}

void Distributed::all_reduce_sum(float* data, int64_t n) const {
  all_reduce(impl_->comm, data, n, MPI_SUM, "Allreduce");
}
void Distributed::all_reduce_sum(double* data, int64_t n) const {
  all_reduce(impl_->comm, data, n, MPI_SUM, "Allreduce");
}
void Distributed::all_reduce_sum(int64_t* data, int64_t n) const {
  all_reduce(impl_->comm, data, n, MPI_SUM, "Allreduce");
}
void Distributed::all_reduce_max(double* data, int64_t n) const {
  all_reduce(impl_->comm, data, n, MPI_MAX, "Allreduce(max)");
}
void Distributed::all_reduce_min(double* data, int64_t n) const {
  all_reduce(impl_->comm, data, n, MPI_MIN, "Allreduce(min)");
}

Distributed::Handle Distributed::start_all_reduce_sum(float* data, int64_t n) const {
  return start_reduce(impl_->comm, impl_->next_handle, impl_->pending, data, n);
}
Distributed::Handle Distributed::start_all_reduce_sum(double* data, int64_t n) const {
  return start_reduce(impl_->comm, impl_->next_handle, impl_->pending, data, n);
}

void Distributed::wait(Handle handle) const {
  auto it = impl_->pending.find(handle);
  KG_CHECK(it != impl_->pending.end(), "Distributed::wait: unknown or already completed handle ", handle);
  std::vector<MPI_Request> reqs = std::move(it->second);
  impl_->pending.erase(it);
  if (reqs.empty()) return;
  check_mpi(MPI_Waitall(static_cast<int>(reqs.size()), reqs.data(), MPI_STATUSES_IGNORE), "Waitall");
}

}  // namespace kg::train
