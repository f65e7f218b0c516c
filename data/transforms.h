// Training augmentation of FFB6D (facts.md §2.2): colour jitter, rgb_add_noise (HSV, sharpen, motion/Gaussian
// blur, Gaussian noise) and the real-background paste for synthetic frames. Every random draw comes from the
// Generator passed in, so (seed, epoch, index) fixes the result.
#pragma once

#include <opencv2/core/mat.hpp>

#include "core/random.h"

namespace kg::data {

struct AugmentOptions {
  bool enabled = true;
  /// torchvision ColorJitter ranges, applied to every training frame.
  double brightness = 0.2, contrast = 0.2, saturation = 0.2, hue = 0.05;
  /// Synthetic frames: rgb_add_noise, then background paste, then rgb_add_noise again with this probability.
  double second_noise_prob = 0.2;
  bool background_paste = true;
};

/// ColorJitter on a CV_8UC3 RGB image in place: brightness, contrast, saturation (factors U[1−x, 1+x]) and
/// hue (shift U[−h, h] of a turn), in a random order, as torchvision does.
void color_jitter(cv::Mat& rgb, const AugmentOptions& opt, Generator& gen);

/// FFB6D's rgb_add_noise on a CV_8UC3 image in place: S×U[1.25,1.45] and V×U[1.15,1.35] (always); p=0.2
/// sharpen; p=0.2 linear motion blur (angle U[0,360), length 1–15); p=0.2 Gaussian blur (3×3 80%, 5×5 20%,
/// σ U[0,1)); Gaussian noise σ = randint(15) (p=0.8) or randint(25); p=0.2 extra N(0, 7) noise.
void rgb_add_noise(cv::Mat& rgb, Generator& gen);

/// Real-background paste: where syn_label is 0, rgb takes back_rgb with the real frame's objects blacked
/// out (back_label > 0 → black). Depth (both metres, CV_32FC1) keeps the synthetic value where valid (> 0);
/// elsewhere it takes the real depth where the real label is 0, else 0 (FFB6D's add_real_back). All images
/// must have the same size; throws kg::Error otherwise.
void paste_real_background(cv::Mat& rgb, cv::Mat& depth_m, const cv::Mat& syn_label, const cv::Mat& back_rgb,
                           const cv::Mat& back_depth_m, const cv::Mat& back_label);

}  // namespace kg::data
