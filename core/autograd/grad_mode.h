// Grad mode: thread-local switch that decides whether ops record backward nodes; NoGradGuard (RAII).
#pragma once

namespace kg {

class GradMode {
 public:
  static bool is_enabled();
  static void set_enabled(bool on);
};

/// Disables graph recording on this thread for its lifetime (inference, optimiser updates, backward itself).
class NoGradGuard {
 public:
  NoGradGuard() : prev_(GradMode::is_enabled()) { GradMode::set_enabled(false); }
  ~NoGradGuard() { GradMode::set_enabled(prev_); }
  NoGradGuard(const NoGradGuard&) = delete;
  NoGradGuard& operator=(const NoGradGuard&) = delete;

 private:
  bool prev_;
};

}  // namespace kg
