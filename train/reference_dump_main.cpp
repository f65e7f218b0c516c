// kgpose_reference_dump: the C++ side of the PyTorch side-by-side (scripts/reference/kgpose_torch.py, issue
// 9). Builds a KGposeNet at a preset with seeded weights and random valid inputs (dropout off), writes
//   weights.safetensors  the state_dict (PyTorch-style keys) and the network config as metadata "config"
//   (JSON) inputs.safetensors   every tensor of KGposeInputs and the loss targets, by name (see write_inputs)
// and with --with-grads runs one training step (train mode, forward, losses, backward) and writes
//   outputs.safetensors  seg_logits, kp_offsets, R, t, rgbd, every loss term, the selected candidate of every
//                        object and the feature-space k-NN tables the local graph embedding used
//   grads.safetensors    every parameter's gradient
//   state_after.safetensors  the state_dict after the step's forward (BatchNorm running statistics)
// --bench N times forward (network + losses), forward + backward and a full step with AdamW over N iterations
// (after one warm-up each) and prints JSON: median / min wall seconds, median process CPU seconds, peak
// memory.
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "../tests/nn/kgpose_test_inputs.h"
#include "core/allocator.h"
#include "core/autograd/grad_mode.h"
#include "core/check.h"
#include "core/ops.h"
#include "core/parallel.h"
#include "core/random.h"
#include "core/serialize.h"
#include "model/batch_tensors.h"
#include "nn/kgpose/graph_embedding.h"
#include "nn/kgpose/heads.h"
#include "nn/kgpose/kgpose_net.h"
#include "nn/kgpose/rotation.h"
#include "nn/kgpose/segment_pool.h"
#include "train/adamw.h"
#include "train/losses.h"
#include "train/pose_loss.h"

namespace fs = std::filesystem;
using namespace kg;
using nn::kgpose::KGposeConfig;
using nn::kgpose::KGposeInputs;
using nn::kgpose::KGposeNet;
using nn::kgpose::KGposeOutputs;

namespace {

struct Args {
  std::string preset = "small";
  int64_t batch = 2;
  uint64_t seed = 1;
  fs::path out;
  bool with_grads = false;
  int bench = 0;
  int threads = 2;
  int64_t model_points = 500;
};

// The classes the four label values stand for (0 = background); 13 (bowl) is symmetric in YCB, so the
// rotation loss exercises both ADD and ADD-S.
const std::vector<int64_t> kLabelClasses{0, 1, 13, 5};
const std::vector<int64_t> kSymmetricIds{13, 16, 19, 20, 21};

KGposeConfig preset_config(const std::string& name) {
  KGposeConfig c;
  if (name == "paper")
    c = KGposeConfig::paper();
  else if (name == "small")
    c = KGposeConfig::small();
  else if (name == "tiny")
    c = test::tiny_kgpose_config();
  else
    KG_FAIL("kgpose_reference_dump: --preset must be tiny, small or paper, got '", name, "'");
  c.rgb_drop_1 = c.rgb_drop_2 = 0.0;  // parity needs a deterministic forward
  c.randla.num_points = c.num_points;
  return c;
}

template <typename V>
std::string json_list(const V& v) {
  std::ostringstream os;
  os << '[';
  for (size_t i = 0; i < v.size(); ++i) os << (i ? ", " : "") << v[i];
  os << ']';
  return os.str();
}

std::string config_json(const KGposeConfig& c) {
  std::ostringstream os;
  os.precision(17);
  os << "{\"num_classes\": " << c.num_classes << ", \"num_keypoints\": " << c.num_keypoints
     << ", \"num_points\": " << c.num_points << ", \"image_height\": " << c.image_height
     << ", \"image_width\": " << c.image_width << ", \"rgb_width_mult\": " << c.rgb_width_mult
     << ", \"randla\": {\"k_n\": " << c.randla.k_n
     << ", \"sub_sampling_ratio\": " << json_list(c.randla.sub_sampling_ratio)
     << ", \"d_out\": " << json_list(c.randla.d_out) << ", \"in_c\": " << c.randla.in_c
     << ", \"bn_eps\": " << c.randla.bn_eps << ", \"bn_momentum\": " << c.randla.bn_momentum << "}"
     << ", \"ds_rgbd_channels\": " << json_list(c.ds_rgbd_channels)
     << ", \"up_rgbd_channels\": " << json_list(c.up_rgbd_channels)
     << ", \"final_rgbd_channels\": " << c.final_rgbd_channels
     << ", \"attention_reduction\": " << c.attention_reduction
     << ", \"attention_spatial_kernel\": " << c.attention_spatial_kernel
     << ", \"short_skips\": " << (c.short_skips ? "true" : "false")
     << ", \"long_skips\": " << (c.long_skips ? "true" : "false") << ", \"bn_momentum\": " << c.bn_momentum
     << ", \"seg_hidden\": " << json_list(c.seg_hidden) << ", \"kp_hidden\": " << json_list(c.kp_hidden)
     << ", \"kp_graph_channels\": " << c.kp_graph_channels << ", \"graph_width\": " << c.graph_width
     << ", \"graph_layers\": " << c.graph_layers << ", \"graph_k\": " << c.graph_k
     << ", \"graph_sparse_ratio\": " << c.graph_sparse_ratio << ", \"graph_out\": " << c.graph_out
     << ", \"pool_background\": " << (c.pool_background ? "true" : "false")
     << ", \"rot_hidden\": " << json_list(c.rot_hidden) << ", \"trans_hidden\": " << json_list(c.trans_hidden)
     << "}";
  return os.str();
}

std::string weights_json(const train::LossWeights& w) {
  std::ostringstream os;
  os.precision(17);
  os << "{\"alpha\": " << w.alpha << ", \"beta\": " << w.beta << ", \"gamma\": " << w.gamma
     << ", \"mu\": " << w.mu << ", \"delta\": " << w.delta << ", \"focal_gamma\": " << w.focal_gamma
     << ", \"focal_detach_weight\": " << (w.focal_detach_weight ? "true" : "false") << "}";
  return os.str();
}

// Everything one training step needs besides the weights.
struct Problem {
  KGposeInputs in;
  model::BatchTargets tg;
  train::ModelPointTable table{1, 0};
};

Problem make_problem(const KGposeConfig& cfg, int64_t B, int64_t model_points, Generator& gen) {
  Problem p;
  p.in = test::random_kgpose_inputs(cfg, B, gen, static_cast<int64_t>(kLabelClasses.size()));
  const int64_t N = cfg.num_points, K = cfg.num_keypoints, I = static_cast<int64_t>(kLabelClasses.size()) - 1;
  std::vector<int64_t> lab = p.in.labels.to_vector<int64_t>();
  for (auto& l : lab) l = kLabelClasses[static_cast<size_t>(l)];
  p.in.labels = from_vector(lab, {B, N});
  p.tg.labels = p.in.labels;
  // One instance per object class and sample: slot i holds class kLabelClasses[i + 1].
  std::vector<int64_t> cls(static_cast<size_t>(B * I));
  for (int64_t b = 0; b < B; ++b)
    for (int64_t i = 0; i < I; ++i)
      cls[static_cast<size_t>(b * I + i)] = kLabelClasses[static_cast<size_t>(i + 1)];
  p.tg.cls_ids = from_vector(cls, {B, I});
  const Tensor R = nn::kgpose::rotation_exp(mul(randn({B, I, 3}, gen), 1.5));  // (B, I, 3, 3)
  const Tensor t = add(mul(randn({B, I, 3, 1}, gen), 0.05), from_vector({0.f, 0.f, 0.85f}, {3, 1}));
  p.tg.RTs = cat({R, t}, 3).contiguous();
  // Per-point targets: the translation of the point's object, random offsets of a few cm on object points.
  const std::vector<float> tv = t.contiguous().to_vector<float>();
  std::vector<float> pt(static_cast<size_t>(B * N * 3), 0.f);
  std::vector<int64_t> inst(static_cast<size_t>(B * N), -1);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t n = 0; n < N; ++n) {
      const int64_t c = lab[static_cast<size_t>(b * N + n)];
      if (c == 0) continue;
      const int64_t i = std::find(kLabelClasses.begin(), kLabelClasses.end(), c) - kLabelClasses.begin() - 1;
      inst[static_cast<size_t>(b * N + n)] = i;
      for (int d = 0; d < 3; ++d)
        pt[static_cast<size_t>((b * N + n) * 3 + d)] = tv[static_cast<size_t>((b * I + i) * 3 + d)];
    }
  p.tg.point_t = from_vector(pt, {B, N, 3});
  p.tg.inst_idx = from_vector(inst, {B, N});
  const Tensor fg = logical_not(eq(p.in.labels, 0.0)).to(DType::f32).reshape({B, 1, N, 1});
  p.tg.kp_offsets = mul(mul(randn({B, K, N, 3}, gen), 0.05), fg).contiguous();
  p.tg.point_R = zeros({B, N, 3, 3});
  p.table = train::ModelPointTable(model_points, 7);
  for (size_t i = 1; i < kLabelClasses.size(); ++i) {
    data::Points3 pts(model_points * 2, 3);
    for (int64_t r = 0; r < pts.rows(); ++r)
      for (int d = 0; d < 3; ++d) pts(r, d) = gen.uniform(-0.06, 0.06);
    p.table.add(kLabelClasses[i], pts);
  }
  return p;
}

TensorMap input_tensors(const Problem& p) {
  const KGposeInputs& in = p.in;
  TensorMap m{{"rgb", in.rgb},
              {"points", in.points},
              {"choose", in.choose},
              {"features", in.randla.features},
              {"labels", in.labels}};
  for (size_t i = 0; i < 4; ++i) {
    const std::string s = std::to_string(i);
    m["xyz." + s] = in.randla.xyz[i];
    m["neigh_idx." + s] = in.randla.neigh_idx[i];
    m["sub_idx." + s] = in.randla.sub_idx[i];
    m["interp_idx." + s] = in.randla.interp_idx[i];
    m["r2p_ds." + s] = in.r2p_ds[i];
    m["p2r_ds." + s] = in.p2r_ds[i];
  }
  for (size_t j = 0; j < 3; ++j) {
    m["r2p_up." + std::to_string(j)] = in.r2p_up[j];
    m["p2r_up." + std::to_string(j)] = in.p2r_up[j];
  }
  m["target.kp_offsets"] = p.tg.kp_offsets;
  m["target.point_t"] = p.tg.point_t;
  m["target.RTs"] = p.tg.RTs;
  m["target.cls_ids"] = p.tg.cls_ids;
  for (int64_t c : p.table.classes()) m["target.model_points." + std::to_string(c)] = p.table.points(c);
  return m;
}

train::LossTerms losses(const KGposeOutputs& out, const Problem& p, const train::LossWeights& w) {
  return train::compute_losses(train::make_loss_inputs(out, p.tg, p.table, kSymmetricIds), w);
}

// The k-NN tables of the local graph embedding, recomputed from the step's outputs exactly as
// LocalGraphEmbedding::forward does (the same modules and ops on the same values), so that the PyTorch side
// can use the very neighbours the C++ chose (float rounding decides near-ties differently). Also returns the
// rotation candidates this recomputation gives, which must equal out.R bit for bit (checked by the caller).
// Runs BatchNorm in training mode again (running statistics move): call after the state was saved.
Tensor recompute_knn(const KGposeNet& net, const KGposeOutputs& out, const KGposeInputs& in, TensorMap& dst) {
  NoGradGuard ng;
  const KGposeConfig& c = net.config();
  const Tensor model = nn::kgpose::model_keypoints_per_point(net.model_keypoints(), out.pose_labels);
  Tensor h = cat({out.rgbd, net.kp_graph->forward(out.kp_votes, model)}, 1);
  const int64_t M = c.num_points / c.graph_sparse_ratio;
  std::vector<Tensor> outs;
  for (int64_t l = 0; l < c.graph_layers; ++l) {
    const std::string pre = "layers." + std::to_string(l) + ".";
    auto dense = std::dynamic_pointer_cast<nn::kgpose::EdgeConv>(net.local_graph->submodule(pre + "dense"));
    auto sparse = std::dynamic_pointer_cast<nn::kgpose::EdgeConv>(net.local_graph->submodule(pre + "sparse"));
    auto fuse = std::dynamic_pointer_cast<nn::Conv1d>(net.local_graph->submodule(pre + "fuse"));
    auto fuse_bn = std::dynamic_pointer_cast<nn::BatchNorm1d>(net.local_graph->submodule(pre + "fuse_bn"));
    KG_CHECK(dense && sparse && fuse && fuse_bn, "kgpose_reference_dump: local_graph layer ", l,
             " has other modules");
    const Tensor kd = nn::kgpose::knn_feature_graph(h, c.graph_k);
    const Tensor hs = h.slice(2, 0, M);
    const Tensor ks = nn::kgpose::knn_feature_graph(hs, c.graph_k);
    dst["knn_dense." + std::to_string(l)] = kd;
    dst["knn_sparse." + std::to_string(l)] = ks;
    const Tensor up = gather_neighbors(sparse->forward(hs, ks), in.randla.interp_idx[0]).squeeze(3);
    h = mish(fuse_bn->forward(fuse->forward(cat({dense->forward(h, kd), up}, 1))));
    outs.push_back(h);
  }
  auto mlp = std::dynamic_pointer_cast<nn::Conv1d>(net.local_graph->submodule("mlp"));
  auto mlp_bn = std::dynamic_pointer_cast<nn::BatchNorm1d>(net.local_graph->submodule("mlp_bn"));
  const Tensor local = mish(mlp_bn->forward(mlp->forward(cat(outs, 1))));
  const Tensor pooled = nn::kgpose::segment_pool(local, out.pose_labels, c.num_classes, c.pool_background);
  return nn::kgpose::rotations_from_head(net.rot_head->forward(pooled));
}

double wall() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
double cpu() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}
int64_t maxrss_bytes() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return static_cast<int64_t>(ru.ru_maxrss) * 1024;
}
int64_t current_rss_bytes() {
  std::ifstream f("/proc/self/statm");
  int64_t size = 0, resident = 0;
  f >> size >> resident;
  return resident * 4096;
}

struct Timing {
  std::vector<double> wall, cpu;
  std::string json() const {
    std::vector<double> w = wall, c = cpu;
    std::sort(w.begin(), w.end());
    std::sort(c.begin(), c.end());
    std::ostringstream os;
    os.precision(6);
    os << "{\"median_s\": " << w[w.size() / 2] << ", \"min_s\": " << w.front()
       << ", \"cpu_median_s\": " << c[c.size() / 2] << ", \"n\": " << w.size() << "}";
    return os.str();
  }
};

template <typename F>
Timing time_it(int n, F&& fn) {
  fn();  // warm-up (allocator caches, first-touch pages)
  Timing t;
  for (int i = 0; i < n; ++i) {
    const double w0 = wall(), c0 = cpu();
    fn();
    t.wall.push_back(wall() - w0);
    t.cpu.push_back(cpu() - c0);
  }
  return t;
}

void run_bench(KGposeNet& net, const Problem& p, int n, const Args& a, int64_t rss_before) {
  const train::LossWeights w;
  net.train();
  train::AdamW opt(net.named_parameters(), train::AdamWOptions{});
  reset_peak_stats();
  const Timing fwd = time_it(n, [&] {
    const KGposeOutputs out = net.forward(p.in);
    (void)losses(out, p, w).total.item();
  });
  const Timing fb = time_it(n, [&] {
    net.zero_grad();
    const KGposeOutputs out = net.forward(p.in);
    losses(out, p, w).total.backward();
  });
  const Timing step = time_it(n, [&] {
    opt.zero_grad();
    const KGposeOutputs out = net.forward(p.in);
    losses(out, p, w).total.backward();
    opt.step();
  });
  const AllocatorStats st = allocator_stats();
  std::cout << "{\"impl\": \"kgpose\", \"preset\": \"" << a.preset << "\", \"batch\": " << a.batch
            << ", \"threads\": " << num_threads() << ", \"forward\": " << fwd.json()
            << ", \"forward_backward\": " << fb.json() << ", \"train_step\": " << step.json()
            << ", \"peak_allocator_bytes\": " << st.peak_reserved_bytes
            << ", \"peak_in_use_bytes\": " << st.peak_in_use_bytes << ", \"maxrss_bytes\": " << maxrss_bytes()
            << ", \"rss_before_bytes\": " << rss_before << "}" << std::endl;
}

int run(const Args& a) {
  set_num_threads(a.threads);
  KG_CHECK(a.batch >= 1, "kgpose_reference_dump: --batch must be >= 1, got ", a.batch);
  const KGposeConfig cfg = preset_config(a.preset);
  Generator gen(a.seed);
  KGposeNet net(cfg, gen);
  net.set_model_keypoints(mul(randn({cfg.num_classes, cfg.num_keypoints, 3}, gen), 0.05));
  const Problem p = make_problem(cfg, a.batch, a.model_points, gen);
  const train::LossWeights w;
  if (!a.out.empty()) {
    fs::create_directories(a.out);
    const MetadataMap meta{{"config", config_json(cfg)},       {"preset", a.preset},
                           {"batch", std::to_string(a.batch)}, {"seed", std::to_string(a.seed)},
                           {"loss_weights", weights_json(w)},  {"symmetric_ids", json_list(kSymmetricIds)}};
    save_safetensors(a.out / "weights.safetensors", net.state_dict(), meta);
    save_safetensors(a.out / "inputs.safetensors", input_tensors(p), meta);
  }
  if (a.with_grads) {
    KG_CHECK(!a.out.empty(), "kgpose_reference_dump: --with-grads needs --out");
    net.train();
    net.zero_grad();
    const KGposeOutputs out = net.forward(p.in);
    TensorMap state_after;
    for (const auto& [k, v] : net.state_dict()) state_after[k] = v.clone();
    const train::LossTerms terms = losses(out, p, w);
    terms.total.backward();
    TensorMap o{{"seg_logits", out.seg_logits},
                {"kp_offsets", out.kp_offsets},
                {"R", out.R},
                {"t", out.t},
                {"rgbd", out.rgbd},
                {"kp_votes", out.kp_votes}};
    for (const auto& [k, v] : std::vector<std::pair<std::string, Tensor>>{{"seg", terms.seg},
                                                                          {"kp", terms.kp},
                                                                          {"geom", terms.geom},
                                                                          {"t", terms.t},
                                                                          {"rot", terms.rot},
                                                                          {"total", terms.total}})
      o["loss." + k] = v;
    // The candidate each object's rotation loss used, in make_loss_inputs' order (sample, slot).
    std::vector<int64_t> sel_b, sel_slot, sel_idx;
    const std::vector<int64_t> cls = p.tg.cls_ids.to_vector<int64_t>();
    const int64_t I = p.tg.cls_ids.size(1);
    for (int64_t b = 0; b < a.batch; ++b)
      for (int64_t i = 0; i < I; ++i) {
        const auto pose =
            nn::kgpose::select_object_pose(out.R, out.t, p.in.labels, b, cls[static_cast<size_t>(b * I + i)]);
        sel_b.push_back(b);
        sel_slot.push_back(i);
        sel_idx.push_back(pose.rotation_index);
      }
    const int64_t O = static_cast<int64_t>(sel_b.size());
    o["select.b"] = from_vector(sel_b, {O});
    o["select.slot"] = from_vector(sel_slot, {O});
    o["select.index"] = from_vector(sel_idx, {O});
    TensorMap grads;
    for (const auto& [k, v] : net.named_parameters())
      grads[k] = v.grad().defined() ? v.grad() : zeros(v.shape(), v.dtype());
    const Tensor R_again = recompute_knn(net, out, p.in, o);
    const double diff = max(abs(sub(R_again, out.R))).item();
    KG_CHECK(diff == 0.0,
             "kgpose_reference_dump: the recomputed local graph differs from the forward's (max |dR| = ",
             diff, "): the dumped k-NN tables would not be the ones the forward used");
    save_safetensors(a.out / "outputs.safetensors", o);
    save_safetensors(a.out / "grads.safetensors", grads);
    save_safetensors(a.out / "state_after.safetensors", state_after);
    std::cerr << "kgpose_reference_dump: " << a.preset << " B=" << a.batch << " total loss "
              << terms.total.item() << " -> " << a.out.string() << "\n";
  }
  if (a.bench > 0) run_bench(net, p, a.bench, a, current_rss_bytes());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "Dumps a seeded KGposeNet, random inputs and one training step for the PyTorch reference "
      "(scripts/reference/kgpose_torch.py), and times forward / backward / AdamW steps."};
  Args a;
  app.add_option("--preset", a.preset, "tiny, small or paper")
      ->check(CLI::IsMember({"tiny", "small", "paper"}));
  app.add_option("--batch", a.batch, "samples per batch");
  app.add_option("--seed", a.seed, "seed of weights and inputs");
  app.add_option("--out", a.out, "directory for the .safetensors files");
  app.add_flag("--with-grads", a.with_grads,
               "run one step and write outputs, grads, state_after, k-NN tables");
  app.add_option("--bench", a.bench,
                 "time N iterations of forward, forward+backward, full AdamW step (JSON)");
  app.add_option("--threads", a.threads, "compute threads")->check(CLI::PositiveNumber);
  app.add_option("--model-points", a.model_points, "model points per class for the rotation loss");
  CLI11_PARSE(app, argc, argv);
  try {
    return run(a);
  } catch (const std::exception& e) {
    std::cerr << "kgpose_reference_dump: " << e.what() << "\n";
    return 1;
  }
}
