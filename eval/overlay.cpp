// Projects model points of poses onto a colour image, one colour per class; readable panels and contact
// sheets.
#include "eval/overlay.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/imgproc.hpp>

#include "core/check.h"
#include "data/ycb_classes.h"

namespace kg::eval {

std::array<unsigned char, 3> class_colour(int class_id) {
  // 21 well-separated colours (Kelly's list without white/black), in class-id order.
  static constexpr std::array<std::array<unsigned char, 3>, 21> kPalette = {
      {{255, 179, 0},   {128, 62, 117}, {255, 104, 0},   {166, 189, 215}, {193, 0, 32},   {206, 162, 98},
       {129, 112, 102}, {0, 125, 52},   {246, 118, 142}, {0, 83, 138},    {255, 122, 92}, {83, 55, 122},
       {255, 142, 0},   {179, 40, 81},  {244, 200, 0},   {127, 24, 13},   {147, 170, 0},  {89, 51, 21},
       {241, 58, 19},   {35, 44, 22},   {0, 200, 255}}};
  if (class_id < 1 || class_id > 21) return {128, 128, 128};
  return kPalette[static_cast<size_t>(class_id - 1)];
}

cv::Mat draw_pose_overlay(const cv::Mat& rgb, const Eigen::Matrix3d& K,
                          const std::vector<PosePrediction>& poses, const ModelSet& models) {
  KG_CHECK(rgb.type() == CV_8UC3, "draw_pose_overlay: expected a CV_8UC3 RGB image, got type ", rgb.type());
  cv::Mat out = rgb.clone();
  for (const PosePrediction& p : poses) {
    auto it = models.find(p.class_id);
    if (it == models.end() || it->second.empty()) continue;
    if (!p.pose.R.allFinite() || !p.pose.t.allFinite()) continue;
    const auto colour = class_colour(p.class_id);
    const ModelCloud& m = it->second.points();
    for (Eigen::Index i = 0; i < m.rows(); ++i) {
      const Eigen::Vector3d x = p.pose.R * m.row(i).transpose() + p.pose.t;
      if (x.z() <= 1e-3) continue;
      const Eigen::Vector3d uvw = K * x;
      const long u = std::lround(uvw.x() / uvw.z());
      const long v = std::lround(uvw.y() / uvw.z());
      if (u < 0 || v < 0 || u >= out.cols || v >= out.rows) continue;
      auto& px = out.at<cv::Vec3b>(static_cast<int>(v), static_cast<int>(u));
      px = cv::Vec3b(colour[0], colour[1], colour[2]);
    }
  }
  return out;
}

int upscale_factor(int width, int min_width) {
  KG_CHECK(width >= 1 && min_width >= 1, "upscale_factor: expected a width and min_width >= 1, got ", width,
           " and ", min_width);
  return std::max(1, (min_width + width - 1) / width);
}

Eigen::Matrix3d scale_intrinsics(const Eigen::Matrix3d& K, int s) {
  Eigen::Matrix3d out = K;
  out.row(0) *= s;
  out.row(1) *= s;
  out(0, 2) += 0.5 * (s - 1);
  out(1, 2) += 0.5 * (s - 1);
  return out;
}

namespace {

const cv::Scalar kWhite(255, 255, 255), kBlack(0, 0, 0);

// Pixel of a camera-frame point, or false when it is behind the camera (z <= 1 cm) or not finite.
bool to_pixel(const Eigen::Matrix3d& K, const Eigen::Vector3d& x, cv::Point2d& px) {
  if (!x.allFinite() || x.z() <= 1e-2) return false;
  const Eigen::Vector3d uvw = K * x;
  px = cv::Point2d(uvw.x() / uvw.z(), uvw.y() / uvw.z());
  return std::isfinite(px.x) && std::isfinite(px.y) && std::abs(px.x) < 1e5 && std::abs(px.y) < 1e5;
}

// Text on a box of the class colour (black or white letters, whichever contrasts), so it reads on any
// background; `at` is the text's lower left corner.
void label(cv::Mat& img, const std::string& text, cv::Point at, const cv::Scalar& colour,
           double scale = 0.5) {
  int base = 0;
  const cv::Size sz = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &base);
  at.x = std::clamp(at.x, 2, std::max(2, img.cols - sz.width - 2));
  at.y = std::clamp(at.y, sz.height + 2, std::max(sz.height + 2, img.rows - base - 2));
  cv::rectangle(img, cv::Rect(at.x - 2, at.y - sz.height - 2, sz.width + 4, sz.height + base + 4), colour,
                cv::FILLED);
  const double luma = 0.299 * colour[0] + 0.587 * colour[1] + 0.114 * colour[2];  // RGB order
  cv::putText(img, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, luma > 110 ? kBlack : kWhite, 1, cv::LINE_AA);
}

cv::Mat with_title(const cv::Mat& img, const std::string& title) {
  if (title.empty()) return img;
  cv::Mat out(img.rows + 24, img.cols, CV_8UC3, cv::Scalar(32, 32, 32));
  img.copyTo(out(cv::Rect(0, 24, img.cols, img.rows)));
  cv::putText(out, title, cv::Point(6, 17), cv::FONT_HERSHEY_SIMPLEX, 0.55, kWhite, 1, cv::LINE_AA);
  return out;
}

std::string class_label(int class_id) {
  return class_id >= 1 && class_id <= 21 ? std::string(data::ycb_class_name(class_id))
                                         : std::to_string(class_id);
}

}  // namespace

cv::Mat draw_pose_panel(const cv::Mat& rgb, const Eigen::Matrix3d& K,
                        const std::vector<PosePrediction>& poses, const ModelSet& models,
                        const std::string& title, int min_width) {
  KG_CHECK(rgb.type() == CV_8UC3 && !rgb.empty(), "draw_pose_panel: expected a CV_8UC3 RGB image, got type ",
           rgb.type());
  KG_CHECK(min_width >= 1, "draw_pose_panel: min_width must be >= 1, got ", min_width);
  const int s = upscale_factor(rgb.cols, min_width);
  cv::Mat img;
  cv::resize(rgb, img, cv::Size(rgb.cols * s, rgb.rows * s), 0, 0,
             s > 1 ? cv::INTER_LINEAR : cv::INTER_NEAREST);
  const Eigen::Matrix3d Ks = scale_intrinsics(K, s);
  for (const PosePrediction& p : poses) {
    const auto it = models.find(p.class_id);
    if (it == models.end() || it->second.empty() || !p.pose.R.allFinite() || !p.pose.t.allFinite()) continue;
    const ModelCloud& m = it->second.points();
    const Eigen::Vector3d lo = m.colwise().minCoeff().transpose(), hi = m.colwise().maxCoeff().transpose();
    const auto c = class_colour(p.class_id);
    const cv::Scalar colour(c[0], c[1], c[2]);
    // The 8 corners (bit k of the index picks hi on axis k) and the 12 edges joining corners one bit apart.
    std::array<cv::Point2d, 8> px;
    std::array<bool, 8> ok{};
    for (int k = 0; k < 8; ++k) {
      const Eigen::Vector3d corner((k & 1) ? hi.x() : lo.x(), (k & 2) ? hi.y() : lo.y(),
                                   (k & 4) ? hi.z() : lo.z());
      ok[static_cast<size_t>(k)] = to_pixel(Ks, p.pose.R * corner + p.pose.t, px[static_cast<size_t>(k)]);
    }
    for (int a = 0; a < 8; ++a)
      for (int bit = 1; bit < 8; bit <<= 1) {
        const int b = a | bit;
        if (b == a || !ok[static_cast<size_t>(a)] || !ok[static_cast<size_t>(b)]) continue;
        cv::line(img, px[static_cast<size_t>(a)], px[static_cast<size_t>(b)], colour, 2, cv::LINE_AA);
      }
    // Axes from the object origin.
    const double len = 0.5 * (hi - lo).maxCoeff();
    cv::Point2d o;
    if (to_pixel(Ks, p.pose.t, o)) {
      const cv::Scalar axis_colour[3] = {cv::Scalar(255, 40, 40), cv::Scalar(40, 220, 40),
                                         cv::Scalar(60, 120, 255)};
      for (int k = 0; k < 3; ++k) {
        cv::Point2d e;
        if (to_pixel(Ks, p.pose.t + len * p.pose.R.col(k), e))
          cv::arrowedLine(img, o, e, axis_colour[k], 2, cv::LINE_AA, 0, 0.15);
      }
    }
    // The name above the box's highest projected corner.
    cv::Point2d top(1e9, 1e9);
    for (int k = 0; k < 8; ++k)
      if (ok[static_cast<size_t>(k)] && px[static_cast<size_t>(k)].y < top.y)
        top = px[static_cast<size_t>(k)];
    if (top.y < 1e9) {
      std::string text = class_label(p.class_id);
      if (p.score >= 0) {
        char buf[16];
        std::snprintf(buf, sizeof(buf), " %.2f", p.score);
        text += buf;
      }
      label(img, text, cv::Point(static_cast<int>(top.x) - 20, static_cast<int>(top.y) - 6), colour);
    }
  }
  return with_title(img, title);
}

cv::Mat draw_prediction_and_truth(const cv::Mat& rgb, const Eigen::Matrix3d& K,
                                  const std::vector<PosePrediction>& predicted,
                                  const std::vector<GtObject>& truth, const ModelSet& models, int min_width) {
  std::vector<PosePrediction> gt;
  for (const GtObject& o : truth) {
    PosePrediction p;
    p.class_id = o.class_id;
    p.pose = o.pose;
    p.score = -1;  // no score on the ground truth
    gt.push_back(p);
  }
  const cv::Mat left = draw_pose_panel(rgb, K, predicted, models, "prediction", min_width);
  const cv::Mat right = draw_pose_panel(rgb, K, gt, models, "ground truth", min_width);
  const int legend = 22;
  cv::Mat out(left.rows + legend, left.cols + right.cols + 4, CV_8UC3, cv::Scalar(32, 32, 32));
  left.copyTo(out(cv::Rect(0, 0, left.cols, left.rows)));
  right.copyTo(out(cv::Rect(left.cols + 4, 0, right.cols, right.rows)));
  cv::putText(out, "3D box and name in the class colour; axes x red, y green, z blue; number: score",
              cv::Point(6, out.rows - 7), cv::FONT_HERSHEY_SIMPLEX, 0.45, kWhite, 1, cv::LINE_AA);
  return out;
}

cv::Mat contact_sheet(const std::vector<cv::Mat>& tiles, const std::vector<std::string>& labels, int columns,
                      int tile_width) {
  KG_CHECK(!tiles.empty(), "contact_sheet: no image");
  KG_CHECK(columns >= 1 && tile_width >= 1, "contact_sheet: expected columns and tile_width >= 1, got ",
           columns, " and ", tile_width);
  KG_CHECK(labels.empty() || labels.size() == tiles.size(), "contact_sheet: ", labels.size(), " labels for ",
           tiles.size(), " images");
  std::vector<cv::Mat> scaled;
  int tile_height = 0;
  for (size_t i = 0; i < tiles.size(); ++i) {
    KG_CHECK(tiles[i].type() == CV_8UC3 && !tiles[i].empty(), "contact_sheet: image ", i,
             " is not a CV_8UC3 image");
    const int h = std::max(
        1, static_cast<int>(std::lround(static_cast<double>(tiles[i].rows) * tile_width / tiles[i].cols)));
    cv::Mat t;
    cv::resize(tiles[i], t, cv::Size(tile_width, h), 0, 0, cv::INTER_AREA);
    tile_height = std::max(tile_height, h);
    scaled.push_back(t);
  }
  const int text = labels.empty() ? 0 : 20, gap = 4;
  const int cols = std::min<int>(columns, static_cast<int>(tiles.size()));
  const int rows = (static_cast<int>(tiles.size()) + cols - 1) / cols;
  cv::Mat out(rows * (tile_height + text + gap) + gap, cols * (tile_width + gap) + gap, CV_8UC3,
              cv::Scalar(32, 32, 32));
  for (size_t i = 0; i < scaled.size(); ++i) {
    const int r = static_cast<int>(i) / cols, c = static_cast<int>(i) % cols;
    const int x = gap + c * (tile_width + gap), y = gap + r * (tile_height + text + gap);
    scaled[i].copyTo(out(cv::Rect(x, y, scaled[i].cols, scaled[i].rows)));
    if (!labels.empty())
      cv::putText(out, labels[i], cv::Point(x + 2, y + tile_height + 15), cv::FONT_HERSHEY_SIMPLEX, 0.45,
                  kWhite, 1, cv::LINE_AA);
  }
  return out;
}

}  // namespace kg::eval
