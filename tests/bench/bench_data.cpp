// Data pipeline timings at the YCB shape (640×480, 12,800 points): full preprocessing per frame, the loader
// on 1 and 2 workers, hole filling, normals, the neighbour-table workload, and its two largest searches by
// GridKnn (data::knn), nanoflann and OpenCV's FLANN.
#include <chrono>
#include <cstdlib>
#include <memory>

#include <benchmark/benchmark.h>
#include <nanoflann.hpp>
#include <opencv2/flann.hpp>

#include "../data/tiny_dataset.h"
#include "data/dataloader.h"
#include "data/depth_fill.h"
#include "data/neighbours.h"
#include "data/normals.h"
#include "data/pointcloud.h"
#include "data/ycb_video.h"

namespace {

using namespace kg::data;
namespace fs = std::filesystem;

// A YCB-sized scene: K1 intrinsics, 4 plates, a background at 1.1 m, and depth holes (a band and scattered
// pixels) so that hole filling has work to do.
struct BenchData {
  fs::path root;
  std::shared_ptr<YcbVideoDataset> ds;
  BenchData() {
    // KG_BENCH_ROOT=<dataset root> times frames of a real or kgpose_synth dataset (split "train") instead.
    if (const char* env = std::getenv("KG_BENCH_ROOT")) {
      root = env;
      DatasetOptions o;
      o.root = root;
      ds = std::make_shared<YcbVideoDataset>(o);
      return;
    }
    testing::TinyScene sc;
    sc.width = 640, sc.height = 480;
    sc.fx = 1066.778, sc.fy = 1067.487, sc.cx = 312.9869, sc.cy = 241.3109;
    sc.background_z = 1.1;
    sc.objects = {{2, 0.3, -0.12, 0.0, 0.7, 0.08},
                  {5, -0.5, 0.14, 0.05, 0.8, 0.06},
                  {10, 1.0, 0.0, -0.1, 0.9, 0.07},
                  {14, 0.1, -0.05, 0.12, 0.75, 0.05}};
    root = testing::make_tiny_root("bench", 8, 0, sc);
    kg::Generator g(1);
    for (int f = 1; f <= 8; ++f) {
      const auto p = frame_paths(root, {1, f}).depth;
      cv::Mat d = read_depth_png(p);
      d(cv::Rect(100, 200, 40, 30)).setTo(0);
      for (int i = 0; i < 640 * 480 / 30; ++i) d.at<uint16_t>(int(g.randint(480)), int(g.randint(640))) = 0;
      write_depth_png(p, d);
    }
    DatasetOptions o;
    o.root = root;
    ds = std::make_shared<YcbVideoDataset>(o);
  }
};

BenchData& data() {
  static BenchData d;
  return d;
}

void BM_FullPreprocessOneFrame(benchmark::State& st) {
  auto& d = data();
  size_t i = 0;
  for (auto _ : st) {
    Sample s = d.ds->get(i++ % d.ds->size(), 0, 0);
    benchmark::DoNotOptimize(s.points.data());
  }
  st.counters["frames/s"] =
      benchmark::Counter(static_cast<double>(st.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_FullPreprocessOneFrame)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(3);

void BM_LoaderWorkers(benchmark::State& st) {
  auto& d = data();
  LoaderOptions o;
  o.batch_size = 1;
  o.num_workers = static_cast<int>(st.range(0));
  o.epoch_size = 16;
  DataLoader dl(d.ds, o);
  int64_t frames = 0, epoch = 0;
  for (auto _ : st) {
    dl.start_epoch(epoch++);
    while (auto b = dl.next()) frames += b->size;
  }
  st.counters["frames/s"] = benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_LoaderWorkers)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(3);

struct FrameMaps {
  cv::Mat depth, filled, xyz;
  std::vector<float> pts;
  Eigen::Matrix3d K;
  FrameMaps() {
    auto& d = data();
    const RawFrame f = read_raw_frame(d.root, d.ds->frame(0));
    K = f.meta.K;
    depth = depth_to_metres(f.depth, f.meta.factor_depth);
    filled = fill_depth_multiscale(depth);
    xyz = backproject(filled, K);
    kg::Generator g(0);
    for (int64_t c : sample_pixels(filled, 12800, g)) {
      const cv::Vec3f p = xyz.at<cv::Vec3f>(int(c / 640), int(c % 640));
      pts.insert(pts.end(), {p[0], p[1], p[2]});
    }
  }
};
FrameMaps& maps() {
  static FrameMaps m;
  return m;
}

void BM_DepthFill(benchmark::State& st) {
  auto& m = maps();
  for (auto _ : st) benchmark::DoNotOptimize(fill_depth_multiscale(m.depth).data);
}
BENCHMARK(BM_DepthFill)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Normals(benchmark::State& st) {
  auto& m = maps();
  for (auto _ : st)
    benchmark::DoNotOptimize(compute_normals(m.filled, m.K(0, 0), m.K(1, 1), m.K(0, 2), m.K(1, 2)).data);
}
BENCHMARK(BM_Normals)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_NeighbourTables(benchmark::State& st) {
  auto& m = maps();
  NeighbourOptions o;
  o.threads = static_cast<int>(st.range(0));
  for (auto _ : st) {
    NeighbourTables t = build_neighbour_tables(m.pts.data(), 12800, m.xyz.ptr<float>(), 480, 640, o);
    benchmark::DoNotOptimize(t.num_queries);
  }
}
BENCHMARK(BM_NeighbourTables)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

// The two largest searches of the workload with each library: 16-NN of 3,200 points among the 76,800
// stride-2 pixels, and 1-NN of those pixels among the 3,200 points.
std::vector<float> stride2_pixels() { return xyz_pyramid_level(maps().xyz, 2); }

void BM_KnnGrid(benchmark::State& st) {  // data::knn: GridKnn
  auto& m = maps();
  const auto pix = stride2_pixels();
  for (auto _ : st) {
    auto a = knn(pix.data(), int64_t(pix.size() / 3), m.pts.data(), 3200, 16);
    auto b = knn(m.pts.data(), 3200, pix.data(), int64_t(pix.size() / 3), 1);
    benchmark::DoNotOptimize(a.idx.data());
    benchmark::DoNotOptimize(b.idx.data());
  }
}
BENCHMARK(BM_KnnGrid)->Unit(benchmark::kMillisecond)->UseRealTime();

struct CloudView {
  const float* p;
  size_t n;
  size_t kdtree_get_point_count() const { return n; }
  float kdtree_get_pt(size_t i, size_t d) const { return p[3 * i + d]; }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;
  }
};
using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, CloudView>, CloudView, 3,
                                                 uint32_t>;
void nanoflann_knn(const float* s, size_t ns, const float* q, size_t nq, int k) {
  const CloudView view{s, ns};
  Tree tree(3, view, nanoflann::KDTreeSingleIndexAdaptorParams(10));
  std::vector<uint32_t> ids(static_cast<size_t>(k)), out(nq * static_cast<size_t>(k));
  std::vector<float> d(static_cast<size_t>(k));
  for (size_t i = 0; i < nq; ++i) {
    nanoflann::KNNResultSet<float, uint32_t> rs(static_cast<uint32_t>(k));
    rs.init(ids.data(), d.data());
    tree.findNeighbors(rs, q + 3 * i, nanoflann::SearchParams(32, 0.0f, true));
    std::copy(ids.begin(), ids.end(), out.begin() + static_cast<std::ptrdiff_t>(i * static_cast<size_t>(k)));
  }
  benchmark::DoNotOptimize(out.data());
}

void BM_KnnNanoflann(benchmark::State& st) {  // the KD-tree data::knn used before GridKnn (leaf size 10)
  auto& m = maps();
  const auto pix = stride2_pixels();
  for (auto _ : st) {
    nanoflann_knn(pix.data(), pix.size() / 3, m.pts.data(), 3200, 16);
    nanoflann_knn(m.pts.data(), 3200, pix.data(), pix.size() / 3, 1);
  }
}
BENCHMARK(BM_KnnNanoflann)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_KnnOpenCvFlann(benchmark::State& st) {
  auto& m = maps();
  auto pix = stride2_pixels();
  cv::Mat P(int(pix.size() / 3), 3, CV_32F, pix.data()), Q(3200, 3, CV_32F, m.pts.data());
  for (auto _ : st) {
    // Exact single KD-tree search (unlimited checks), comparable with nanoflann's.
    cv::flann::Index ia(P, cv::flann::KDTreeIndexParams(1), cvflann::FLANN_DIST_L2);
    cv::Mat i1, d1, i2, d2;
    ia.knnSearch(Q, i1, d1, 16, cv::flann::SearchParams(cvflann::FLANN_CHECKS_UNLIMITED));
    cv::flann::Index ib(Q, cv::flann::KDTreeIndexParams(1), cvflann::FLANN_DIST_L2);
    ib.knnSearch(P, i2, d2, 1, cv::flann::SearchParams(cvflann::FLANN_CHECKS_UNLIMITED));
    benchmark::DoNotOptimize(i1.data);
    benchmark::DoNotOptimize(i2.data);
  }
}
BENCHMARK(BM_KnnOpenCvFlann)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
