// The per-frame preprocessing chain of FFB6D (facts.md §2.2-2.5) with kgpose's defaults (design.md).
#include "data/ycb_video.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/check.h"
#include "data/bop_dataset.h"
#include "data/grid_knn.h"
#include "data/pointcloud.h"
#include "data/ycb_classes.h"

namespace kg::data {

namespace fs = std::filesystem;

RawFrame read_raw_frame(const fs::path& root, const FrameId& id, ImageSize expect) {
  RawFrame f;
  f.id = id;
  f.paths = frame_paths(root, id);
  // Without an expected size, the depth image's header decides which of the two is named when they differ.
  if (expect.width <= 0 || expect.height <= 0) check_frame_sizes(f.paths.color, f.paths.depth);
  f.rgb = read_color_png(f.paths.color, expect);
  const ImageSize sz{f.rgb.cols, f.rgb.rows};
  f.depth = read_depth_png(f.paths.depth, sz);
  f.label = read_label_png(f.paths.label, sz);  // checks the class ids (0..21)
  f.meta = read_ycb_meta(f.paths.meta);
  check_meta_poses(f.meta, f.paths.meta);
  return f;
}

YcbVideoDataset::YcbVideoDataset(DatasetOptions opt) : opt_(std::move(opt)) {
  KG_CHECK(fs::is_directory(opt_.root), "dataset root ", opt_.root, " is not a folder");
  KG_CHECK(opt_.num_points > 0, "dataset: num_points must be > 0, got ", opt_.num_points);
  KG_CHECK(opt_.input_scale > 0 && opt_.input_scale <= 1, "dataset: input_scale must be in (0, 1], got ",
           opt_.input_scale);
  model_paths_ = {opt_.root, opt_.keypoint_dir, {}};
  if (opt_.bop) {
    model_paths_.bop_obj_ids = opt_.bop_obj_ids;
    if (!model_paths_.bop()) model_paths_.bop_obj_ids = ycbv_bop_obj_ids();
    bop_ = std::make_shared<const BopDataset>(opt_.root, opt_.split, model_paths_.bop_obj_ids);
  }
  if (!opt_.frames.empty()) {
    frames_ = opt_.frames;
  } else if (bop_) {
    frames_ = bop_->frames();
  } else {
    const fs::path list = resolve_split(opt_.root, opt_.split);
    frames_ = read_split_list(list);
    KG_CHECK(!frames_.empty(), "split list ", list, " is empty");
  }
  for (size_t i = 0; i < frames_.size(); ++i) (frames_[i].synthetic() ? syn_ : real_).push_back(i);
  backgrounds_ = opt_.background_frames;
  if (backgrounds_.empty())
    for (size_t i : real_) backgrounds_.push_back(frames_[i]);
}

const ObjectModel& YcbVideoDataset::model(int cls) const {
  KG_CHECK(cls >= 1 && cls <= kNumYcbObjects, "class id ", cls, " out of range 1..", kNumYcbObjects);
  std::lock_guard<std::mutex> lock(model_mutex_);
  auto& slot = models_[static_cast<size_t>(cls - 1)];
  if (!slot) {
    auto m = std::make_shared<const ObjectModel>(load_object_model(model_paths_, cls));
    if (opt_.check_model_units) check_model_extent(m->points, model_paths_.points(cls).string());
    slot = std::move(m);
  }
  return *slot;
}

RawFrame YcbVideoDataset::read_raw(const FrameId& id, ImageSize expect) const {
  return bop_ ? bop_->read(id, expect) : read_raw_frame(opt_.root, id, expect);
}

YcbMeta YcbVideoDataset::read_meta(const FrameId& id) const {
  if (bop_) return bop_->annotations(id);
  const fs::path path = frame_paths(opt_.root, id).meta;
  YcbMeta meta = read_ycb_meta(path);
  check_meta_poses(meta, path);
  return meta;
}

Sample YcbVideoDataset::get(size_t i, uint64_t seed, uint64_t epoch) const {
  Generator gen = Generator::derive(seed, {epoch, static_cast<uint64_t>(i)});
  return load(frame(i), gen, opt_.augment);
}

namespace {

// The (9) point row of pixel (v, u): xyz (m), rgb / 255, normal.
void point_row(float* o, const cv::Mat& xyz, const cv::Mat& rgb, const cv::Mat& normals, int v, int u) {
  const cv::Vec3f x = xyz.at<cv::Vec3f>(v, u);
  const cv::Vec3b col = rgb.at<cv::Vec3b>(v, u);
  const cv::Vec3f n = normals.at<cv::Vec3f>(v, u);
  for (int k = 0; k < 3; ++k) {
    o[k] = x[k];
    o[3 + k] = col[k] / 255.0f;
    o[6 + k] = n[k];
  }
}

// Sample::dense_points / dense_nearest of the pixels with measured depth (depth_m before hole filling) from
// the xyz map of the measured depth (the filling's blur moves an object's edge pixels towards what is behind
// it), the colour and normal maps and the sampled points (N, 3).
void add_dense_pixels(Sample& s, const cv::Mat& depth_m, const cv::Mat& xyz, const cv::Mat& rgb,
                      const cv::Mat& normals, const std::vector<float>& pts3) {
  const int W = rgb.cols;
  const int64_t HW = static_cast<int64_t>(rgb.rows) * W;
  s.dense_points.assign(static_cast<size_t>(HW * 9), 0.f);
  s.dense_nearest.assign(static_cast<size_t>(HW), -1);
  std::vector<int64_t> valid;
  std::vector<float> q;
  for (int64_t pix = 0; pix < HW; ++pix) {
    const int v = static_cast<int>(pix / W), u = static_cast<int>(pix % W);
    if (depth_m.at<float>(v, u) <= 1e-8f || xyz.at<cv::Vec3f>(v, u)[2] <= 1e-8f) continue;
    float* o = s.dense_points.data() + 9 * pix;
    point_row(o, xyz, rgb, normals, v, u);
    q.insert(q.end(), o, o + 3);
    valid.push_back(pix);
  }
  const GridKnn knn(pts3.data(), s.num_points, 1);
  std::vector<int64_t> nearest(valid.size());
  knn.query_rows(q.data(), 0, static_cast<int64_t>(valid.size()), 1, nearest.data());
  for (size_t i = 0; i < valid.size(); ++i) s.dense_nearest[static_cast<size_t>(valid[i])] = nearest[i];
  for (int64_t n = 0; n < s.num_points; ++n) {
    const size_t pix = static_cast<size_t>(s.choose[static_cast<size_t>(n)]);
    if (s.dense_nearest[pix] >= 0) s.dense_nearest[pix] = n;  // a measured pixel: its own point
  }
}

}  // namespace

Sample preprocess_frame(cv::Mat rgb, cv::Mat depth, cv::Mat label, Eigen::Matrix3d K,
                        const DatasetOptions& opt, Generator& gen, const std::string& depth_name) {
  KG_CHECK(rgb.type() == CV_8UC3 && depth.type() == CV_32FC1 && rgb.size() == depth.size(),
           "preprocess_frame: expected an 8-bit RGB image and a float depth map of one size (depth ",
           depth_name, "), got ", rgb.cols, "x", rgb.rows, " and ", depth.cols, "x", depth.rows);
  KG_CHECK(label.empty() || (label.type() == CV_8UC1 && label.size() == rgb.size()),
           "preprocess_frame: the label image of ", depth_name,
           " must be 8-bit and of the colour image's size");
  if (opt.input_scale != 1.0) {
    const int w = std::max(1, static_cast<int>(std::lround(rgb.cols * opt.input_scale)));
    const int h = std::max(1, static_cast<int>(std::lround(rgb.rows * opt.input_scale)));
    const double sx = double(w) / rgb.cols, sy = double(h) / rgb.rows;
    cv::Mat r2, d2, l2;
    cv::resize(rgb, r2, cv::Size(w, h), 0, 0, cv::INTER_AREA);
    // Nearest (OpenCV takes source pixel floor(x / s)): depth is never interpolated across object edges, and
    // a kept pixel u' = u·s back-projects exactly with fx·s, cx·s.
    cv::resize(depth, d2, cv::Size(w, h), 0, 0, cv::INTER_NEAREST);
    if (!label.empty()) cv::resize(label, l2, cv::Size(w, h), 0, 0, cv::INTER_NEAREST);
    rgb = r2, depth = d2, label = l2;
    K.row(0) *= sx;
    K.row(1) *= sy;
  }

  Sample s;
  s.height = rgb.rows, s.width = rgb.cols, s.num_points = opt.num_points;
  s.K = K;
  s.valid_depth_pixels = count_valid_depth(depth);
  KG_CHECK(s.valid_depth_pixels > 0, "depth image ", depth_name, " has no valid pixel (all zero)");

  cv::Mat filled = opt.fill_holes ? fill_depth_multiscale(depth, opt.fill) : depth;
  s.filled_depth_pixels = count_valid_depth(filled);
  if (s.filled_depth_pixels < opt.min_valid_points) {
    // Hole filling drops depths beyond fill.max_depth: a frame read at a wrong depth scale loses them all.
    const double med = median_valid_depth(depth);
    const std::string warning = depth_scale_warning(med, 0);
    std::ostringstream filling;
    if (opt.fill_holes)
      filling << " after hole filling (which keeps depths below " << opt.fill.max_depth << " m; before it "
              << s.valid_depth_pixels << ")";
    KG_CHECK(false, "depth image ", depth_name, " has only ", s.filled_depth_pixels, " valid pixels",
             filling.str(), ", fewer than min_valid_points = ", opt.min_valid_points, "; ",
             warning.empty() ? "median depth " + std::to_string(med) + " m" : warning);
  }

  NormalOptions nopt = opt.normals;
  nopt.ring = std::max(1, static_cast<int>(std::lround(nopt.ring * opt.input_scale)));
  const cv::Mat normals = compute_normals(filled, K(0, 0), K(1, 1), K(0, 2), K(1, 2), nopt);
  const cv::Mat xyz = backproject(filled, K);
  s.choose = sample_pixels(filled, opt.num_points, gen);

  const auto N = static_cast<size_t>(opt.num_points);
  const int W = rgb.cols;
  s.points.resize(N * 9);
  s.labels.resize(N);
  std::vector<float> pts3(N * 3);
  for (size_t p = 0; p < N; ++p) {
    const int64_t c = s.choose[p];
    const int v = static_cast<int>(c / W), u = static_cast<int>(c % W);
    float* o = s.points.data() + 9 * p;
    point_row(o, xyz, rgb, normals, v, u);
    std::copy(o, o + 3, pts3.data() + 3 * p);
    s.labels[p] = label.empty() ? 0 : label.at<uint8_t>(v, u);
  }

  const size_t HW = static_cast<size_t>(rgb.rows) * W;
  s.rgb.resize(3 * HW);
  s.rgb_labels.resize(HW);
  for (int v = 0; v < rgb.rows; ++v) {
    const cv::Vec3b* row = rgb.ptr<cv::Vec3b>(v);
    const uint8_t* lrow = label.empty() ? nullptr : label.ptr<uint8_t>(v);
    for (int u = 0; u < W; ++u) {
      const size_t q = static_cast<size_t>(v) * W + u;
      for (int c = 0; c < 3; ++c)
        s.rgb[c * HW + q] = (row[u][c] / 255.0f - kImagenetMean[c]) / kImagenetStd[c];
      s.rgb_labels[q] = lrow ? lrow[u] : 0;
    }
  }

  if (opt.dense_pixels) add_dense_pixels(s, depth, backproject(depth, K), rgb, normals, pts3);
  if (opt.build_tables) {
    KG_CHECK(xyz.isContinuous(), "internal: xyz map not continuous");
    s.tables =
        build_neighbour_tables(pts3.data(), opt.num_points, xyz.ptr<float>(), rgb.rows, W, opt.neighbours);
  }
  return s;
}

Sample YcbVideoDataset::load(const FrameId& id, Generator& gen, bool augment) const {
  RawFrame raw = read_raw(id, opt_.image_size);
  // Models first: a missing model or keypoint file fails before any heavy work.
  std::vector<const ObjectModel*> inst_models;
  for (int c : raw.meta.cls_indexes) inst_models.push_back(&model(c));

  cv::Mat rgb = raw.rgb, label = raw.label;
  cv::Mat depth = depth_to_metres(raw.depth, raw.meta.factor_depth);
  Eigen::Matrix3d K = raw.meta.K;

  if (augment && opt_.aug.enabled) {
    color_jitter(rgb, opt_.aug, gen);
    if (id.synthetic()) {
      rgb_add_noise(rgb, gen);
      if (opt_.aug.background_paste && !backgrounds_.empty()) {
        const FrameId& bid = backgrounds_[gen.randint(backgrounds_.size())];
        RawFrame back = read_raw(bid, {rgb.cols, rgb.rows});
        paste_real_background(rgb, depth, label, back.rgb,
                              depth_to_metres(back.depth, back.meta.factor_depth), back.label);
      }
      if (gen.uniform() < opt_.aug.second_noise_prob) rgb_add_noise(rgb, gen);
    }
  }

  Sample s = preprocess_frame(rgb, depth, label, K, opt_, gen, raw.paths.depth.string());
  s.id = id;
  s.factor_depth = raw.meta.factor_depth;
  s.targets = build_pose_targets(raw.meta, inst_models, s.points.data(), 9, s.labels.data(), opt_.num_points,
                                 opt_.max_instances);
  return s;
}

}  // namespace kg::data
