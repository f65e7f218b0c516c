// IP-Basic fill_in_multiscale with FFB6D's YCB thresholds (0.01 m valid, bins 1 m / 2 m, max depth 3 m).
#include "data/depth_fill.h"

#include <opencv2/imgproc.hpp>

#include "core/check.h"

namespace kg::data {

namespace {

constexpr float kValid = 0.01f;

// out[m] = src[m] where mask is set (cv::Mat::copyTo with a mask, spelled out for float maps).
void assign_where(cv::Mat& dst, const cv::Mat& src, const cv::Mat& mask) { src.copyTo(dst, mask); }

// For each column, clears the mask above the first pixel whose value exceeds kValid. A column with no valid
// pixel keeps its whole mask, as IP-Basic's np.argmax of an all-false column returns 0.
cv::Mat top_mask(const cv::Mat& d) {
  cv::Mat mask(d.rows, d.cols, CV_8UC1, cv::Scalar(255));
  for (int c = 0; c < d.cols; ++c) {
    int top = 0;  // np.argmax(all False) == 0: an empty column keeps its whole mask, as in IP-Basic
    for (int r = 0; r < d.rows; ++r)
      if (d.at<float>(r, c) > kValid) {
        top = r;
        break;
      }
    for (int r = 0; r < top; ++r) mask.at<uint8_t>(r, c) = 0;
  }
  return mask;
}

}  // namespace

cv::Mat fill_depth_multiscale(const cv::Mat& depth_m, const DepthFillOptions& opt) {
  KG_CHECK(depth_m.type() == CV_32FC1, "fill_depth_multiscale: expected CV_32FC1 metres, got type ",
           depth_m.type());
  const float max_depth = static_cast<float>(opt.max_depth);
  const cv::Mat valid = depth_m > kValid;
  const cv::Mat near = valid & (depth_m <= 1.0f);
  const cv::Mat med = (depth_m > 1.0f) & (depth_m <= 2.0f);
  const cv::Mat far = depth_m > 2.0f;

  // Invert so that dilation (a max filter) prefers nearer surfaces.
  cv::Mat inv = depth_m.clone();
  cv::Mat tmp = max_depth - depth_m;
  assign_where(inv, tmp, valid);

  auto dilate_bin = [&](const cv::Mat& bin, int k) {
    cv::Mat masked = cv::Mat::zeros(inv.size(), CV_32FC1);
    inv.copyTo(masked, bin);
    cv::Mat out;
    cv::dilate(masked, out, cv::getStructuringElement(cv::MORPH_CROSS, cv::Size(k, k)));
    return out;
  };
  const cv::Mat d_far = dilate_bin(far, 3), d_med = dilate_bin(med, 5), d_near = dilate_bin(near, 7);
  cv::Mat s2 = inv.clone();
  assign_where(s2, d_far, d_far > kValid);
  assign_where(s2, d_med, d_med > kValid);
  assign_where(s2, d_near, d_near > kValid);

  const cv::Mat full5 = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5));
  cv::Mat s3;
  cv::morphologyEx(s2, s3, cv::MORPH_CLOSE, full5);

  cv::Mat s4 = s3.clone(), blurred;
  cv::medianBlur(s3, blurred, 5);
  assign_where(s4, blurred, s3 > kValid);

  cv::Mat empty = (s4 <= kValid) & top_mask(s4);
  cv::Mat dil9;
  cv::dilate(s4, dil9, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(9, 9)));
  cv::Mat s5 = s4.clone();
  assign_where(s5, dil9, empty);

  cv::Mat s6 = s5.clone();
  cv::Mat tmask = top_mask(s5);
  if (opt.extrapolate) {
    for (int c = 0; c < s6.cols; ++c) {
      int top = 0;
      for (int r = 0; r < s6.rows; ++r)
        if (s6.at<float>(r, c) > kValid) {
          top = r;
          break;
        }
      const float v = s6.at<float>(top, c);
      for (int r = 0; r < top; ++r) s6.at<float>(r, c) = v;
    }
    tmask.setTo(255);
  }

  cv::Mat s7 = s6;
  for (int i = 0; i < 6; ++i) {
    cv::Mat e = (s7 < kValid) & tmask, dil;
    cv::dilate(s7, dil, full5);
    assign_where(s7, dil, e);
  }
  cv::medianBlur(s7, blurred, 5);
  const cv::Mat final_valid = (s7 > kValid) & tmask;
  assign_where(s7, blurred, final_valid);
  if (opt.bilateral) {
    cv::bilateralFilter(s7, blurred, 5, 0.5, 2.0);
    assign_where(s7, blurred, final_valid);
  }

  cv::Mat out = s7.clone();
  tmp = max_depth - s7;
  assign_where(out, tmp, s7 > kValid);
  return out;
}

}  // namespace kg::data
