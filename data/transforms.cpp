// Colour augmentation and background paste (OpenCV on 8-bit RGB; the draws from an explicit Generator).
#include "data/transforms.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/check.h"

namespace kg::data {

namespace {

cv::Mat grey_of(const cv::Mat& rgb_f) {  // rgb_f: CV_32FC3 in 0..255, ITU-R 601 luma as torchvision
  cv::Mat g;
  cv::cvtColor(rgb_f, g, cv::COLOR_RGB2GRAY);
  return g;
}

void blend(cv::Mat& img, const cv::Mat& other, double f) {  // img = f·img + (1−f)·other, clipped later
  cv::addWeighted(img, f, other, 1.0 - f, 0.0, img);
  cv::min(cv::max(img, 0.0), 255.0, img);
}

void add_gaussian_noise(cv::Mat& img_f, double sigma, Generator& gen) {
  if (sigma <= 0) return;
  float* p = img_f.ptr<float>();
  const size_t n = img_f.total() * 3;
  for (size_t i = 0; i < n; ++i) p[i] += static_cast<float>(gen.normal(0.0, sigma));
}

}  // namespace

void color_jitter(cv::Mat& rgb, const AugmentOptions& opt, Generator& gen) {
  KG_CHECK(rgb.type() == CV_8UC3, "color_jitter: expected CV_8UC3 RGB");
  cv::Mat f;
  rgb.convertTo(f, CV_32FC3);
  std::array<int, 4> order = {0, 1, 2, 3};
  shuffle(order.begin(), order.end(), gen);
  const double b = gen.uniform(1 - opt.brightness, 1 + opt.brightness);
  const double c = gen.uniform(1 - opt.contrast, 1 + opt.contrast);
  const double s = gen.uniform(1 - opt.saturation, 1 + opt.saturation);
  const double h = gen.uniform(-opt.hue, opt.hue);
  for (int op : order) {
    if (op == 0) {
      f *= b;
      cv::min(f, 255.0, f);
    } else if (op == 1) {
      const double mean = cv::mean(grey_of(f))[0];
      cv::Mat m(f.size(), CV_32FC3, cv::Scalar::all(mean));
      blend(f, m, c);
    } else if (op == 2) {
      cv::Mat g3;
      cv::cvtColor(grey_of(f), g3, cv::COLOR_GRAY2RGB);
      blend(f, g3, s);
    } else if (h != 0) {
      // Hue rotation in float HSV (H in degrees), as torchvision's adjust_hue shifts H by h of a full turn.
      cv::Mat hsv;
      cv::Mat f01 = f / 255.0;
      cv::cvtColor(f01, hsv, cv::COLOR_RGB2HSV);
      for (int y = 0; y < hsv.rows; ++y) {
        cv::Vec3f* p = hsv.ptr<cv::Vec3f>(y);
        for (int x = 0; x < hsv.cols; ++x)
          p[x][0] = static_cast<float>(std::fmod(p[x][0] + h * 360.0 + 360.0, 360.0));
      }
      cv::cvtColor(hsv, f01, cv::COLOR_HSV2RGB);
      f = f01 * 255.0;
    }
  }
  f.convertTo(rgb, CV_8UC3);  // saturating, rounding
}

void rgb_add_noise(cv::Mat& rgb, Generator& gen) {
  KG_CHECK(rgb.type() == CV_8UC3, "rgb_add_noise: expected CV_8UC3 RGB");
  // HSV step. FFB6D converts its RGB array as if it were BGR; S and V do not depend on the channel order,
  // so converting RGB as RGB gives the same result.
  {
    cv::Mat hsv;
    cv::cvtColor(rgb, hsv, cv::COLOR_RGB2HSV);
    const double fs = gen.uniform(1.25, 1.45), fv = gen.uniform(1.15, 1.35);
    for (int y = 0; y < hsv.rows; ++y) {
      cv::Vec3b* p = hsv.ptr<cv::Vec3b>(y);
      for (int x = 0; x < hsv.cols; ++x) {
        // numpy uint16 multiply by a float then clip: truncation towards zero.
        p[x][1] = static_cast<uint8_t>(std::min(255.0, std::floor(p[x][1] * fs)));
        p[x][2] = static_cast<uint8_t>(std::min(255.0, std::floor(p[x][2] * fv)));
      }
    }
    cv::cvtColor(hsv, rgb, cv::COLOR_HSV2RGB);
  }
  if (gen.uniform() > 0.8) {  // sharpen
    cv::Mat k(3, 3, CV_32F, cv::Scalar(-1.0f));
    k.at<float>(1, 1) = static_cast<float>(gen.uniform() * 3 + 9);
    k /= cv::sum(k)[0];
    cv::filter2D(rgb, rgb, -1, k);
  }
  if (gen.uniform() > 0.8) {  // linear motion blur
    const int angle = static_cast<int>(gen.uniform() * 360);
    const int len = static_cast<int>(gen.uniform() * 15) + 1;
    cv::Mat k = cv::Mat::zeros(len, len, CV_32F);
    const double a = angle * M_PI / 180.0, cx = (len - 1) / 2.0;
    for (int i = 0; i < len; ++i) {
      const double t = i - cx;
      const int x = static_cast<int>(std::lround(cx + t * std::cos(a))),
                y = static_cast<int>(std::lround(cx + t * std::sin(a)));
      if (x >= 0 && x < len && y >= 0 && y < len) k.at<float>(y, x) = 1.0f;
    }
    k /= std::max(1.0, cv::sum(k)[0]);
    cv::filter2D(rgb, rgb, -1, k);
  }
  if (gen.uniform() > 0.8) {
    const int ks = gen.uniform() > 0.2 ? 3 : 5;
    cv::GaussianBlur(rgb, rgb, cv::Size(ks, ks), gen.uniform());
  }
  cv::Mat f;
  rgb.convertTo(f, CV_32FC3);
  const double sigma = static_cast<double>(gen.uniform() > 0.2 ? gen.randint(15) : gen.randint(25));
  add_gaussian_noise(f, sigma, gen);
  if (gen.uniform() > 0.8) add_gaussian_noise(f, 7.0, gen);
  f.convertTo(rgb, CV_8UC3);  // clip to 0..255
}

void paste_real_background(cv::Mat& rgb, cv::Mat& depth_m, const cv::Mat& syn_label, const cv::Mat& back_rgb,
                           const cv::Mat& back_depth_m, const cv::Mat& back_label) {
  const cv::Size sz = rgb.size();
  KG_CHECK(depth_m.size() == sz && syn_label.size() == sz && back_rgb.size() == sz &&
               back_depth_m.size() == sz && back_label.size() == sz,
           "paste_real_background: image sizes differ (synthetic ", sz.width, "x", sz.height, ", background ",
           back_rgb.cols, "x", back_rgb.rows, ")");
  for (int y = 0; y < sz.height; ++y) {
    cv::Vec3b* c = rgb.ptr<cv::Vec3b>(y);
    float* d = depth_m.ptr<float>(y);
    const uint8_t* sl = syn_label.ptr<uint8_t>(y);
    const cv::Vec3b* bc = back_rgb.ptr<cv::Vec3b>(y);
    const float* bd = back_depth_m.ptr<float>(y);
    const uint8_t* bl = back_label.ptr<uint8_t>(y);
    for (int x = 0; x < sz.width; ++x) {
      // As FFB6D's add_real_back: the depth fallback applies wherever the synthetic depth is invalid.
      if (!(d[x] > 0)) d[x] = bl[x] > 0 ? 0.f : bd[x];
      if (sl[x] == 0) c[x] = bl[x] > 0 ? cv::Vec3b(0, 0, 0) : bc[x];
    }
  }
}

}  // namespace kg::data
