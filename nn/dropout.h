// Dropout / Dropout2d layers. Each owns its Generator (seeded from the one given at construction), so a
// forward needs no RNG argument and the stream can still be checkpointed or reseeded through generator().
#pragma once

#include "core/random.h"
#include "nn/sequential.h"

namespace kg::nn {

/// Inverted dropout of single elements (torch.nn.Dropout); identity in eval mode.
class Dropout : public UnaryModule {
 public:
  /// Draws one 64-bit seed from gen for its own stream. Throws unless 0 <= p <= 1.
  Dropout(double p, Generator& gen);
  Tensor forward(const Tensor& x) const override;
  double p() const { return p_; }
  /// The module's stream (forward advances it; mutable because forward is const like every layer's).
  Generator& generator() const { return gen_; }

 private:
  double p_;
  mutable Generator gen_;
};

/// Channel dropout (torch.nn.Dropout2d): zeroes whole (b, c) planes of x: (B, C, ...).
class Dropout2d : public UnaryModule {
 public:
  Dropout2d(double p, Generator& gen);
  Tensor forward(const Tensor& x) const override;
  double p() const { return p_; }
  Generator& generator() const { return gen_; }

 private:
  double p_;
  mutable Generator gen_;
};

}  // namespace kg::nn
