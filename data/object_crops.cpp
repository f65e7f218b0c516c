// Ground-truth object crops (see object_crops.h).
#include "data/object_crops.h"

#include <algorithm>
#include <cmath>
#include <exception>
#include <mutex>

#include "core/check.h"
#include "core/parallel.h"
#include "data/pointcloud.h"

namespace kg::data {
namespace {

// The crops of one frame, in meta instance order.
std::vector<ObjectCrop> frame_crops(const YcbVideoDataset& ds, const FrameId& id,
                                    const ObjectCropOptions& opt, Generator& gen) {
  const DatasetOptions& o = ds.options();
  const RawFrame raw = ds.read_raw(id, o.image_size);
  DatasetOptions every = o;
  every.build_tables = false;
  every.augment = false;
  every.fill_holes =
      false;  // measured depth only: a filled pixel at an object's edge may hold the table's depth
  // All pixels of the (scaled) image: sample_pixels then keeps every valid one (and repeats some).
  const int64_t w = std::max<int64_t>(1, std::lround(raw.rgb.cols * o.input_scale));
  const int64_t h = std::max<int64_t>(1, std::lround(raw.rgb.rows * o.input_scale));
  every.num_points = w * h;
  const Sample s = preprocess_frame(raw.rgb, depth_to_metres(raw.depth, raw.meta.factor_depth), raw.label,
                                    raw.meta.K, every, gen, raw.paths.depth.string());

  const size_t I = raw.meta.cls_indexes.size();
  std::vector<std::vector<int64_t>> members(I);  // point rows of each instance, each pixel once
  std::vector<char> seen(static_cast<size_t>(w * h), 0);
  for (int64_t p = 0; p < s.num_points; ++p) {
    const int64_t pixel = s.choose[static_cast<size_t>(p)];
    if (seen[static_cast<size_t>(pixel)]) continue;
    seen[static_cast<size_t>(pixel)] = 1;
    const int64_t c = s.labels[static_cast<size_t>(p)];
    if (c == 0) continue;
    for (size_t i = I; i-- > 0;)  // (a repeated class: the later instance; left out below)
      if (raw.meta.cls_indexes[i] == c) {
        members[i].push_back(p);
        break;
      }
  }
  std::vector<ObjectCrop> out;
  for (size_t i = 0; i < I; ++i) {
    // A class twice in the frame: its label mask holds both objects, which no one pose fits.
    if (std::count(raw.meta.cls_indexes.begin(), raw.meta.cls_indexes.end(), raw.meta.cls_indexes[i]) > 1)
      continue;
    std::vector<int64_t>& m = members[i];
    if (static_cast<int64_t>(m.size()) < opt.min_points) continue;
    if (static_cast<int64_t>(m.size()) > opt.max_points) {
      shuffle(m.begin(), m.end(), gen);
      m.resize(static_cast<size_t>(opt.max_points));
    }
    ObjectCrop crop;
    crop.cls = raw.meta.cls_indexes[i];
    const Pose34& P = raw.meta.poses[i];
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) crop.R[r * 3 + c] = static_cast<float>(P(r, c));
      crop.t[r] = static_cast<float>(P(r, 3));
    }
    crop.points.reserve(m.size() * 9);
    for (int64_t p : m) {
      const float* row = s.points.data() + 9 * p;
      crop.points.insert(crop.points.end(), row, row + 9);
    }
    out.push_back(std::move(crop));
  }
  return out;
}

}  // namespace

std::vector<ObjectCrop> extract_object_crops(const YcbVideoDataset& ds, const ObjectCropOptions& opt,
                                             uint64_t seed) {
  KG_CHECK(opt.max_points >= 1 && opt.min_points >= 1,
           "extract_object_crops: max_points and min_points must be >= 1, got ", opt.max_points, " and ",
           opt.min_points);
  const int64_t F = static_cast<int64_t>(ds.size());
  std::vector<std::vector<ObjectCrop>> per_frame(static_cast<size_t>(F));
  std::exception_ptr error;
  std::mutex error_mutex;
  parallel_for(0, F, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t f = lo; f < hi; ++f) {
      try {
        Generator gen = Generator::derive(seed, {static_cast<uint64_t>(f)});
        per_frame[static_cast<size_t>(f)] = frame_crops(ds, ds.frame(static_cast<size_t>(f)), opt, gen);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
      }
    }
  });
  if (error) std::rethrow_exception(error);
  std::vector<ObjectCrop> crops;
  for (std::vector<ObjectCrop>& v : per_frame)
    for (ObjectCrop& c : v) crops.push_back(std::move(c));
  return crops;
}

CropBatch sample_object_crops(const std::vector<ObjectCrop>& crops, int64_t K, int64_t M, Generator& gen,
                              double cut) {
  KG_CHECK(!crops.empty(), "sample_object_crops: no object crops (no instance with enough valid pixels)");
  KG_CHECK(K >= 1 && M >= 1, "sample_object_crops: K and M must be >= 1, got ", K, " and ", M);
  KG_CHECK(cut >= 0 && cut < 1, "sample_object_crops: cut must be in [0, 1), got ", cut);
  CropBatch b;
  b.K = K, b.M = M;
  b.points.resize(static_cast<size_t>(K * M * 9));
  b.labels.resize(static_cast<size_t>(K * M));
  b.cls.resize(static_cast<size_t>(K));
  b.R.resize(static_cast<size_t>(K * 9));
  b.t.resize(static_cast<size_t>(K * 3));
  for (int64_t k = 0; k < K; ++k) {
    const ObjectCrop& c = crops[gen.randint(crops.size())];
    const int64_t P = c.size();
    std::vector<int64_t> order(static_cast<size_t>(P));
    for (int64_t p = 0; p < P; ++p) order[static_cast<size_t>(p)] = p;
    if (cut > 0 && gen.bernoulli(0.5)) {
      // Keep the points on the near side of a line across the image plane: the ones of smallest projection
      // onto a random direction, all but a share f in [0, cut).
      const double angle = gen.uniform(0.0, 2.0 * M_PI), f = gen.uniform(0.0, cut);
      const double dx = std::cos(angle), dy = std::sin(angle);
      std::vector<std::pair<double, int64_t>> proj(static_cast<size_t>(P));
      for (int64_t p = 0; p < P; ++p) {
        const float* q = c.points.data() + 9 * p;
        proj[static_cast<size_t>(p)] = {dx * q[0] + dy * q[1], p};
      }
      std::sort(proj.begin(), proj.end());
      const int64_t keep =
          std::max<int64_t>(1, P - static_cast<int64_t>(std::floor(f * static_cast<double>(P))));
      order.resize(static_cast<size_t>(keep));
      for (int64_t p = 0; p < keep; ++p) order[static_cast<size_t>(p)] = proj[static_cast<size_t>(p)].second;
    }
    const int64_t kept = static_cast<int64_t>(order.size());
    shuffle(order.begin(), order.end(), gen);
    for (int64_t m = 0; m < M; ++m) {
      const float* src = c.points.data() + 9 * order[static_cast<size_t>(m % kept)];
      std::copy(src, src + 9, b.points.data() + (k * M + m) * 9);
      b.labels[static_cast<size_t>(k * M + m)] = c.cls;
    }
    b.cls[static_cast<size_t>(k)] = c.cls;
    std::copy(c.R, c.R + 9, b.R.data() + k * 9);
    std::copy(c.t, c.t + 3, b.t.data() + k * 3);
  }
  return b;
}

}  // namespace kg::data
