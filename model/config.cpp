// Config schema table, YAML reading with key-naming errors, --set overrides, validation and YAML dump.
#include "model/config.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <set>
#include <variant>

#include "model/net_factory.h"

#include "core/atomic_file.h"
#include "core/check.h"
#include "core/thread_limit.h"

namespace kg::model {

namespace {

using FieldPtr = std::variant<bool*, int64_t*, double*, std::string*, std::vector<int64_t>*>;

struct Field {
  std::string key;  // "section.name"
  FieldPtr ptr;
  const char* doc;
};

const char* const kSections[] = {"model", "data", "train", "eval"};

// The schema: one line per key. Order = dump order.
std::vector<Field> fields(Config& c) {
  ModelConfig& m = c.model;
  DataConfig& d = c.data;
  TrainConfig& t = c.train;
  EvalConfig& e = c.eval;
  return {
      {"model.n_classes", &m.n_classes, "segmentation classes including background"},
      {"model.n_keypoints", &m.n_keypoints, "keypoints per object"},
      {"model.pretrained_resnet", &m.pretrained_resnet,
       "converted ImageNet ResNet34 .safetensors; empty: random init"},
      {"model.rgb_width_mult", &m.rgb_width_mult, "scales every channel count of the ResNet34-PSP branch"},
      {"model.rgb_drop_1", &m.rgb_drop_1, "Dropout2d after the PSP module"},
      {"model.rgb_drop_2", &m.rgb_drop_2, "Dropout2d after the first two RGB decoder stages"},
      {"model.randla_d_out", &m.randla_d_out, "RandLA-Net widths of the 4 levels (outputs are 2x)"},
      {"model.randla_k", &m.randla_k, "k of RandLA-Net's xyz neighbour tables"},
      {"model.randla_sub_ratio", &m.randla_sub_ratio,
       "points kept per level: N/ratio (also the sparse graph)"},
      {"model.ds_rgbd_channels", &m.ds_rgbd_channels, "RGB-D feature widths of the 4 encoder stages"},
      {"model.up_rgbd_channels", &m.up_rgbd_channels, "RGB-D feature widths of the 3 decoder stages"},
      {"model.final_rgbd_channels", &m.final_rgbd_channels,
       "width of the final RGB-D feature at all N points"},
      {"model.attention_reduction", &m.attention_reduction, "CBAM channel-gate reduction"},
      {"model.attention_spatial_kernel", &m.attention_spatial_kernel, "image spatial-gate kernel (odd)"},
      {"model.short_skips", &m.short_skips, "attentional short skip connections"},
      {"model.long_skips", &m.long_skips, "attentional long skip connections"},
      {"model.bn_momentum", &m.bn_momentum, "BatchNorm momentum outside RandLA-Net (PyTorch convention)"},
      {"model.seg_hidden", &m.seg_hidden, "segmentation head hidden widths"},
      {"model.kp_hidden", &m.kp_hidden, "keypoint-offset head hidden widths"},
      {"model.kp_graph_channels", &m.kp_graph_channels, "keypoint-graph embedding width"},
      {"model.graph_width", &m.graph_width, "local graph embedding layer width"},
      {"model.graph_layers", &m.graph_layers, "local graph embedding layers"},
      {"model.graph_k", &m.graph_k, "k of the feature-space k-NN graphs"},
      {"model.graph_out", &m.graph_out, "aggregated local graph feature width"},
      {"model.pool_background", &m.pool_background, "also pool the background segment"},
      {"model.rot_hidden", &m.rot_hidden, "rotation head hidden widths"},
      {"model.trans_hidden", &m.trans_hidden, "translation head hidden widths"},
      {"model.object_encoder", &m.object_encoder,
       "point MLP widths of an object-level rotation encoder (segment-centred points, max-pooled per "
       "segment) "
       "feeding the rotation head instead of the local graph feature; empty: the paper's head"},
      {"model.object_translation", &m.object_translation,
       "with model.object_encoder: the translation too, as the segment's mean point plus an offset regressed "
       "from "
       "the encoder (false: the paper's translation head)"},
      {"model.object_inplane_augment", &m.object_inplane_augment,
       "with model.object_encoder: in training, turn each segment's points by a random angle about the "
       "camera ray "
       "through its centre and the encoder's output back (an exact augmentation of the view)"},
      {"model.object_outlier_factor", &m.object_outlier_factor,
       "with model.object_encoder: a segment's points farther than this many median distances from its "
       "median "
       "point are left out of its encoding and mean (0: none)"},
      {"model.object_normals", &m.object_normals,
       "with model.object_encoder: the point normals among its input channels (besides xyz and rgb)"},
      {"model.object_dense", &m.object_dense,
       "with model.object_encoder: at inference the encoder reads every pixel with depth of a predicted "
       "segment "
       "(each pixel labelled as its nearest sampled point), not only the sampled points"},
      {"model.pixel_seg_head", &m.pixel_seg_head,
       "a segmentation head on the RGB branch's full-resolution features, trained on every pixel's label "
       "(train.pixel_seg_weight) beside the point segmentation (not the paper's)"},
      {"data.kind", &d.kind, "ycb, synthetic or bop (a BOP-format root; splits are its folders)"},
      {"data.root", &d.root, "dataset root"},
      {"data.train_split", &d.train_split, "training split / list name"},
      {"data.val_split", &d.val_split, "validation split / list name"},
      {"data.image_height", &d.image_height, "network input height (pixels, after input_scale)"},
      {"data.image_width", &d.image_width, "network input width (pixels, after input_scale)"},
      {"data.input_scale", &d.input_scale, "resize factor for frames and intrinsics"},
      {"data.n_points", &d.n_points, "points sampled per frame"},
      {"data.n_model_points", &d.n_model_points, "model points used by the rotation loss"},
      {"data.real_ratio", &d.real_ratio, "share of real frames per epoch (rest synthetic)"},
      {"data.augment", &d.augment, "training augmentation"},
      {"data.rgb_normalization", &d.rgb_normalization, "imagenet or none"},
      {"data.symmetric_ids", &d.symmetric_ids, "classes scored with ADD-S"},
      {"data.bop_obj_ids", &d.bop_obj_ids,
       "data.kind bop: the obj_id of each class 1, 2, ... in order (0: not in the dataset)"},
      {"data.num_workers", &d.num_workers, "data loader threads"},
      {"data.loader_nice", &d.loader_nice,
       "added to the loader threads' nice value, 0..19: they fill the compute threads' idle time (0: same "
       "priority)"},
      {"train.epochs", &t.epochs, "epochs"},
      {"train.batch_size", &t.batch_size,
       "frames per step over all processes (mpirun -np W: batch_size / W each)"},
      {"train.sync_bn", &t.sync_bn,
       "MPI runs: synchronise BatchNorm statistics over all processes (false: local)"},
      {"train.optimizer", &t.optimizer, "adamw"},
      {"train.lr", &t.lr, "peak learning rate (one-cycle max_lr)"},
      {"train.weight_decay", &t.weight_decay, "decoupled weight decay"},
      {"train.beta1", &t.beta1, "Adam beta1 (cycled when cycle_momentum)"},
      {"train.beta2", &t.beta2, "Adam beta2"},
      {"train.eps", &t.eps, "Adam epsilon"},
      {"train.no_decay_bn_bias", &t.no_decay_bn_bias, "no weight decay on BatchNorm and bias parameters"},
      {"train.schedule", &t.schedule, "one_cycle or constant"},
      {"train.pct_start", &t.pct_start, "one-cycle: share of steps increasing the lr"},
      {"train.div_factor", &t.div_factor, "one-cycle: initial lr = lr / div_factor"},
      {"train.final_div_factor", &t.final_div_factor, "one-cycle: final lr = initial lr / final_div_factor"},
      {"train.anneal_strategy", &t.anneal_strategy, "one-cycle: cos or linear"},
      {"train.cycle_momentum", &t.cycle_momentum, "one-cycle: cycle beta1"},
      {"train.base_momentum", &t.base_momentum, "one-cycle: lowest beta1"},
      {"train.max_momentum", &t.max_momentum, "one-cycle: highest beta1"},
      {"train.focal_gamma", &t.focal_gamma, "focal loss gamma"},
      {"train.focal_detach_weight", &t.focal_detach_weight,
       "FFB6D's focal variant: no gradient through (1-p)^gamma"},
      {"train.seg_class_balance", &t.seg_class_balance,
       "segmentation loss: weight each point by (count of its class in the batch)^-p, mean weight 1; 0 (the "
       "paper): unweighted, 1: every class present counts alike"},
      {"train.alpha", &t.alpha, "weight of the segmentation loss"},
      {"train.beta", &t.beta, "weight of the keypoint-offset loss"},
      {"train.gamma", &t.gamma, "weight of the keypoint-geometry loss"},
      {"train.mu", &t.mu, "weight of the translation loss inside the delta term"},
      {"train.delta_first", &t.delta_first, "delta of the pose term before delta_switch"},
      {"train.delta_second", &t.delta_second, "delta of the pose term after delta_switch"},
      {"train.delta_switch", &t.delta_switch, "fraction of the epochs using delta_first"},
      {"train.object_encoder_lr", &t.object_encoder_lr,
       "peak lr of the model.object_encoder parameters (their own optimiser groups); 0: train.lr"},
      {"train.object_crops", &t.object_crops,
       "with model.object_encoder: per step, this many ground-truth object crops of the training split "
       "(every "
       "valid pixel under an instance's mask) also train the encoder (0: none)"},
      {"train.object_crop_points", &t.object_crop_points, "points sampled from each object crop"},
      {"train.object_crop_cut", &t.object_crop_cut,
       "augmentation: every other crop loses a random share in [0, cut) of its points beyond a line across "
       "the "
       "image plane (an object partly missed by a predicted segment); 0: whole crops"},
      {"train.object_crop_weight", &t.object_crop_weight,
       "weight of the object crops' pose loss (rot + mu t)"},
      {"train.object_crop_pretrain_steps", &t.object_crop_pretrain_steps,
       "with train.object_crops: steps of the object encoder alone on crops (its own AdamW, constant lr "
       "train.object_encoder_lr) before the network's first step of a new run (0: none)"},
      {"train.object_crop_threads", &t.object_crop_threads,
       "> 0: the crop stream runs beside the network's steps on its own thread with this many compute "
       "threads "
       "(the network keeps the others), as many crop steps as fit, instead of train.object_crops crops "
       "inside "
       "each network step; needs delta_first = delta_second = 0 (the encoder then learns from the crops "
       "only) and "
       "not deterministic; under MPI the crops run inside the steps (0: inside the steps)"},
      {"train.pixel_seg_weight", &t.pixel_seg_weight,
       "with model.pixel_seg_head: weight of its focal loss, averaged over all pixels of the batch"},
      {"train.rot_candidates", &t.rot_candidates,
       "rotation candidates per object in the rotation loss: the selected one plus evenly spaced others (1: "
       "paper)"},
      {"train.precise_bn_batches", &t.precise_bn_batches,
       "before each validation re-estimate the BatchNorm running statistics over N training batches (0: "
       "off)"},
      {"train.grad_norm_every", &t.grad_norm_every,
       "every N steps record each weighted loss term's gradient norm per parameter group (diagnostic; 0: "
       "off)"},
      {"train.seed", &t.seed, "seed of every random stream"},
      {"train.deterministic", &t.deterministic, "single-threaded bit-reproducible mode"},
      {"train.num_threads", &t.num_threads, "compute threads; 0: all cores"},
      {"train.log_every", &t.log_every, "steps between metric records"},
      {"train.checkpoint_every", &t.checkpoint_every, "steps between checkpoints; 0: every epoch end"},
      {"train.keep_last", &t.keep_last, "step checkpoints kept (besides best)"},
      {"train.max_steps", &t.max_steps, "stop after this many steps; 0: no limit"},
      {"train.max_minutes", &t.max_minutes, "stop with a checkpoint after this wall time; 0: no limit"},
      {"eval.split", &e.split, "split evaluated during training"},
      {"eval.every_epochs", &e.every_epochs, "evaluate every N epochs; 0: only at the end"},
      {"eval.max_frames", &e.max_frames, "frames evaluated; 0: the whole split"},
      {"eval.batch_size", &e.batch_size, "evaluation batch size"},
      {"eval.auc_max_threshold", &e.auc_max_threshold, "AUC range in metres"},
      {"eval.pose_solver", &e.pose_solver,
       "pose from the network: regression (the paper's candidate selection) or keypoints (least-squares "
       "fit)"},
      {"eval.icp_iterations", &e.icp_iterations,
       "ICP iterations refining each pose on its segment's depth points (not the paper's; 0: off)"},
      {"eval.icp_max_distance", &e.icp_max_distance, "metres: ICP pairs farther apart are never inliers"},
  };
}

size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (size_t j = 1; j <= b.size(); ++j)
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

std::string leaf_of(const std::string& key) { return key.substr(key.find('.') + 1); }

// " (did you mean X?)" or "".
std::string suggestion(const std::string& key, const std::vector<std::string>& known) {
  std::string best;
  size_t best_d = SIZE_MAX;
  const std::string leaf = leaf_of(key);
  for (const std::string& k : known) {
    // The same name in another section is the likeliest mistake.
    const size_t d = leaf_of(k) == leaf ? 1 : edit_distance(key, k);
    if (d < best_d) best_d = d, best = k;
  }
  const size_t limit = std::max<size_t>(2, key.size() / 4);
  return best_d <= limit ? " (did you mean " + best + "?)" : "";
}

std::string where(const std::string& source, const YAML::Node& n) {
  const YAML::Mark mk = n.Mark();
  return mk.line >= 0 ? source + ":" + std::to_string(mk.line + 1) : source;
}

std::string describe(const YAML::Node& n) {
  switch (n.Type()) {
    case YAML::NodeType::Null: return "nothing (null)";
    case YAML::NodeType::Scalar:  // a huge value is cut: the message must stay readable
      return n.Scalar().size() <= 80 ? "'" + n.Scalar() + "'"
                                     : "'" + n.Scalar().substr(0, 60) + "...' (" +
                                           std::to_string(n.Scalar().size()) + " characters)";
    case YAML::NodeType::Sequence: return "a list";
    case YAML::NodeType::Map: return "a mapping";
    default: return "an undefined value";
  }
}

bool parse_int(const std::string& s, int64_t* out) {
  const char* b = s.data();
  const char* e = s.data() + s.size();
  if (b != e && *b == '+') ++b;
  auto [p, ec] = std::from_chars(b, e, *out);
  return b != e && ec == std::errc() && p == e;
}

bool parse_double(const std::string& s, double* out) {
  // Decimal only: strtod alone would also read hexadecimal ("0x10" = 16), "inf" and "nan".
  if (s.empty() || s.find_first_not_of("0123456789+-.eE") != std::string::npos) return false;
  char* end = nullptr;
  *out = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size() && std::isfinite(*out);
}

bool parse_bool(const std::string& s, bool* out) {
  if (s == "true" || s == "True" || s == "TRUE") return *out = true, true;
  if (s == "false" || s == "False" || s == "FALSE") return *out = false, true;
  return false;
}

// Whether s is well-formed UTF-8 (no overlong forms, no surrogates, at most U+10FFFF). YAML text is UTF-8; a
// value that is not would be written back with U+FFFD in place of its bad bytes (yaml-cpp's emitter), so a
// run's config.yaml would no longer read back as the config it ran with (found by fuzzing).
bool valid_utf8(const std::string& s) {
  const auto* b = reinterpret_cast<const unsigned char*>(s.data());
  const size_t n = s.size();
  for (size_t i = 0; i < n;) {
    const unsigned c = b[i];
    size_t len = 0;
    unsigned cp = 0;
    if (c < 0x80) {
      ++i;
      continue;
    } else if ((c & 0xe0) == 0xc0) {
      len = 2, cp = c & 0x1f;
    } else if ((c & 0xf0) == 0xe0) {
      len = 3, cp = c & 0x0f;
    } else if ((c & 0xf8) == 0xf0) {
      len = 4, cp = c & 0x07;
    } else {
      return false;
    }
    if (i + len > n) return false;
    for (size_t k = 1; k < len; ++k) {
      if ((b[i + k] & 0xc0) != 0x80) return false;
      cp = (cp << 6) | (b[i + k] & 0x3f);
    }
    static const unsigned kMin[5] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < kMin[len] || cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff)) return false;
    i += len;
  }
  return true;
}

// Sets one field from a YAML node; `ctx` prefixes errors ("file:line: key").
void set_field(const Field& f, const YAML::Node& n, const std::string& ctx) {
  std::visit(
      [&](auto* p) {
        using T = std::remove_pointer_t<decltype(p)>;
        if constexpr (std::is_same_v<T, std::string>) {
          if (n.IsNull()) {
            *p = "";
            return;
          }
          KG_CHECK(n.IsScalar(), ctx, ": expected a string, got ", describe(n));
          KG_CHECK(valid_utf8(n.Scalar()), ctx,
                   ": the value is not valid UTF-8 (config files are UTF-8 text)");
          *p = n.Scalar();
        } else if constexpr (std::is_same_v<T, bool>) {
          KG_CHECK(n.IsScalar() && parse_bool(n.Scalar(), p), ctx, ": expected true or false, got ",
                   describe(n));
        } else if constexpr (std::is_same_v<T, int64_t>) {
          KG_CHECK(n.IsScalar() && parse_int(n.Scalar(), p), ctx, ": expected an integer, got ", describe(n));
        } else if constexpr (std::is_same_v<T, double>) {
          KG_CHECK(n.IsScalar() && parse_double(n.Scalar(), p), ctx, ": expected a number, got ",
                   describe(n));
        } else {
          KG_CHECK(n.IsSequence(), ctx, ": expected a list of integers, got ", describe(n));
          std::vector<int64_t> v;
          for (size_t i = 0; i < n.size(); ++i) {
            int64_t x = 0;
            KG_CHECK(n[i].IsScalar() && parse_int(n[i].Scalar(), &x), ctx, "[", i,
                     "]: expected an integer, got ", describe(n[i]));
            v.push_back(x);
          }
          *p = std::move(v);
        }
      },
      f.ptr);
}

const Field* find_field(const std::vector<Field>& fs, const std::string& key) {
  for (const Field& f : fs)
    if (f.key == key) return &f;
  return nullptr;
}

std::string fmt_double(double v) {
  char buf[64];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, v);
  std::string s(buf, p);
  // Keep it a float to a YAML reader ("40" would read as an int elsewhere).
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}

void apply_node(Config& cfg, const YAML::Node& root, const std::string& source) {
  if (root.IsNull()) return;  // an empty file: all defaults
  KG_CHECK(root.IsMap(), where(source, root),
           ": expected a mapping with sections model / data / train / eval, got ", describe(root));
  std::vector<Field> fs = fields(cfg);
  std::vector<std::string> keys;
  for (const Field& f : fs) keys.push_back(f.key);
  std::set<std::string> seen;
  for (const auto& sec : root) {
    const std::string name = sec.first.as<std::string>();
    KG_CHECK(std::find(std::begin(kSections), std::end(kSections), name) != std::end(kSections),
             where(source, sec.first), ": ", name, ": unknown section (expected model, data, train or eval)");
    KG_CHECK(seen.insert(name).second, where(source, sec.first), ": ", name, ": duplicate section");
    if (sec.second.IsNull()) continue;
    KG_CHECK(sec.second.IsMap(), where(source, sec.second), ": ", name, ": expected a mapping of keys, got ",
             describe(sec.second));
    for (const auto& kv : sec.second) {
      const std::string key = name + "." + kv.first.as<std::string>();
      const Field* f = find_field(fs, key);
      KG_CHECK(f != nullptr, where(source, kv.first), ": ", key, ": unknown key", suggestion(key, keys));
      KG_CHECK(seen.insert(key).second, where(source, kv.first), ": ", key, ": duplicate key");
      set_field(*f, kv.second, where(source, kv.second) + ": " + key);
    }
  }
}

}  // namespace

std::vector<std::string> config_keys() {
  Config c;
  std::vector<std::string> out;
  for (const Field& f : fields(c)) out.push_back(f.key);
  return out;
}

void apply_override(Config& cfg, const std::string& assignment) {
  const size_t eq = assignment.find('=');
  KG_CHECK(eq != std::string::npos && eq > 0, "--set ", assignment,
           ": expected key=value (e.g. train.lr=0.001)");
  const std::string key = assignment.substr(0, eq);
  const std::string value = assignment.substr(eq + 1);
  std::vector<Field> fs = fields(cfg);
  const Field* f = find_field(fs, key);
  if (f == nullptr) KG_FAIL("--set ", key, ": unknown key", suggestion(key, config_keys()));
  YAML::Node n;
  try {
    n = YAML::Load(value);
  } catch (const YAML::Exception& e) {
    KG_FAIL("--set ", key, ": cannot read the value '", value, "' as YAML: ", e.msg);
  }
  set_field(*f, n, "--set " + key);
}

Config parse_config(const std::string& text, const std::string& source,
                    const std::vector<std::string>& overrides) {
  Config cfg;
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    KG_FAIL(source, ":", e.mark.line + 1, ": invalid YAML: ", e.msg);
  }
  try {
    apply_node(cfg, root, source);
  } catch (const YAML::Exception& e) {
    KG_FAIL(source, ":", e.mark.line + 1, ": ", e.msg);
  }
  for (const std::string& o : overrides) apply_override(cfg, o);
  validate_config(cfg, source);
  return cfg;
}

Config load_config(const std::filesystem::path& file, const std::vector<std::string>& overrides) {
  return parse_config(read_text_file(file), file.string(), overrides);
}

void validate_config(const Config& c, const std::string& source) {
  const std::string prefix = source.empty() ? "" : source + ": ";
  auto need = [&](bool ok, const char* key, const std::string& what, auto value) {
    KG_CHECK(ok, prefix, key, ": ", what, ", got ", value);
  };
  need(c.model.n_classes >= 2, "model.n_classes", "expected >= 2", c.model.n_classes);
  need(c.model.n_keypoints >= 2, "model.n_keypoints", "expected >= 2", c.model.n_keypoints);
  need(c.model.graph_layers >= 1, "model.graph_layers", "expected >= 1", c.model.graph_layers);
  need(c.model.graph_k >= 1, "model.graph_k", "expected >= 1", c.model.graph_k);
  need(c.model.randla_d_out.size() == 4, "model.randla_d_out", "expected 4 widths",
       c.model.randla_d_out.size());
  need(c.model.ds_rgbd_channels.size() == 4, "model.ds_rgbd_channels", "expected 4 widths",
       c.model.ds_rgbd_channels.size());
  need(c.model.up_rgbd_channels.size() == 3, "model.up_rgbd_channels", "expected 3 widths",
       c.model.up_rgbd_channels.size());
  need(c.model.randla_sub_ratio >= 2, "model.randla_sub_ratio", "expected >= 2", c.model.randla_sub_ratio);
  need(c.data.kind == "ycb" || c.data.kind == "synthetic" || c.data.kind == "bop", "data.kind",
       "expected ycb, synthetic or bop", "'" + c.data.kind + "'");
  need(c.data.bop_obj_ids.size() <= 21, "data.bop_obj_ids", "expected at most 21 entries (classes 1..21)",
       c.data.bop_obj_ids.size());
  {
    std::vector<int64_t> ids;
    for (int64_t id : c.data.bop_obj_ids) {
      need(id >= 0 && id <= 1000000, "data.bop_obj_ids", "expected obj_ids 0..1000000 (0: no object)", id);
      need(id == 0 || std::find(ids.begin(), ids.end(), id) == ids.end(), "data.bop_obj_ids",
           "expected each obj_id once", id);
      ids.push_back(id);
    }
  }
  need(c.data.image_height >= 8 && c.data.image_height <= 8192, "data.image_height", "expected 8..8192",
       c.data.image_height);
  need(c.data.image_width >= 8 && c.data.image_width <= 8192, "data.image_width", "expected 8..8192",
       c.data.image_width);
  need(c.data.input_scale > 0 && c.data.input_scale <= 4, "data.input_scale", "expected in (0, 4]",
       c.data.input_scale);
  // At most one point per pixel: also bounds the buffers of a frame before anything allocates them.
  need(c.data.n_points >= 1 && c.data.n_points <= c.data.image_height * c.data.image_width, "data.n_points",
       "expected 1..data.image_height x data.image_width = " +
           std::to_string(c.data.image_height * c.data.image_width) + " (one point per pixel at most)",
       c.data.n_points);
  need(c.data.n_model_points >= 1, "data.n_model_points", "expected >= 1", c.data.n_model_points);
  need(c.data.real_ratio >= 0 && c.data.real_ratio <= 1, "data.real_ratio", "expected in [0, 1]",
       c.data.real_ratio);
  need(c.data.rgb_normalization == "imagenet" || c.data.rgb_normalization == "none", "data.rgb_normalization",
       "expected imagenet or none", "'" + c.data.rgb_normalization + "'");
  for (int64_t id : c.data.symmetric_ids)
    need(id >= 1 && id < c.model.n_classes, "data.symmetric_ids",
         "expected class ids in [1, model.n_classes - 1 = " + std::to_string(c.model.n_classes - 1) + "]",
         id);
  need(c.data.num_workers >= 0 && c.data.num_workers <= kMaxThreads, "data.num_workers",
       "expected 0.." + std::to_string(kMaxThreads), c.data.num_workers);
  need(c.data.loader_nice >= 0 && c.data.loader_nice <= 19, "data.loader_nice", "expected 0..19",
       c.data.loader_nice);
  const TrainConfig& t = c.train;
  need(t.epochs >= 1, "train.epochs", "expected >= 1", t.epochs);
  need(t.batch_size >= 1, "train.batch_size", "expected >= 1", t.batch_size);
  need(t.optimizer == "adamw", "train.optimizer", "expected adamw", "'" + t.optimizer + "'");
  need(t.lr > 0, "train.lr", "expected > 0", t.lr);
  need(t.weight_decay >= 0, "train.weight_decay", "expected >= 0", t.weight_decay);
  need(t.beta1 >= 0 && t.beta1 < 1, "train.beta1", "expected in [0, 1)", t.beta1);
  need(t.beta2 >= 0 && t.beta2 < 1, "train.beta2", "expected in [0, 1)", t.beta2);
  need(t.eps > 0, "train.eps", "expected > 0", t.eps);
  need(t.schedule == "one_cycle" || t.schedule == "constant", "train.schedule",
       "expected one_cycle or constant", "'" + t.schedule + "'");
  need(t.pct_start > 0 && t.pct_start < 1, "train.pct_start", "expected in (0, 1)", t.pct_start);
  need(t.div_factor > 0, "train.div_factor", "expected > 0", t.div_factor);
  need(t.final_div_factor > 0, "train.final_div_factor", "expected > 0", t.final_div_factor);
  need(t.anneal_strategy == "cos" || t.anneal_strategy == "linear", "train.anneal_strategy",
       "expected cos or linear", "'" + t.anneal_strategy + "'");
  need(t.base_momentum >= 0 && t.base_momentum < 1, "train.base_momentum", "expected in [0, 1)",
       t.base_momentum);
  need(t.max_momentum >= t.base_momentum && t.max_momentum < 1, "train.max_momentum",
       "expected in [train.base_momentum, 1)", t.max_momentum);
  need(t.focal_gamma >= 0, "train.focal_gamma", "expected >= 0", t.focal_gamma);
  need(t.seg_class_balance >= 0 && t.seg_class_balance <= 1, "train.seg_class_balance", "expected in [0, 1]",
       t.seg_class_balance);
  for (auto [key, v] : {std::pair{"train.alpha", t.alpha},
                        {"train.beta", t.beta},
                        {"train.gamma", t.gamma},
                        {"train.mu", t.mu},
                        {"train.delta_first", t.delta_first},
                        {"train.delta_second", t.delta_second}})
    need(v >= 0, key, "expected >= 0", v);
  need(t.delta_switch >= 0 && t.delta_switch <= 1, "train.delta_switch", "expected in [0, 1]",
       t.delta_switch);
  need(t.rot_candidates >= 1, "train.rot_candidates", "expected >= 1", t.rot_candidates);
  need(t.object_crops >= 0, "train.object_crops", "expected >= 0", t.object_crops);
  need(t.object_crop_points >= 1, "train.object_crop_points", "expected >= 1", t.object_crop_points);
  need(t.object_crop_cut >= 0 && t.object_crop_cut < 1, "train.object_crop_cut", "expected in [0, 1)",
       t.object_crop_cut);
  need(t.object_crop_weight >= 0, "train.object_crop_weight", "expected >= 0", t.object_crop_weight);
  need(t.object_crop_pretrain_steps >= 0, "train.object_crop_pretrain_steps", "expected >= 0",
       t.object_crop_pretrain_steps);
  need(t.object_crop_pretrain_steps == 0 || t.object_crops > 0, "train.object_crop_pretrain_steps",
       "needs train.object_crops > 0 (the crops per step), got object_crop_pretrain_steps",
       t.object_crop_pretrain_steps);
  need(t.object_crops == 0 || !c.model.object_encoder.empty(), "train.object_crops",
       "needs model.object_encoder (the crops train it), got object_crops", t.object_crops);
  need(t.object_crop_threads >= 0 && t.object_crop_threads < kMaxThreads, "train.object_crop_threads",
       "expected 0.." + std::to_string(kMaxThreads - 1), t.object_crop_threads);
  if (t.object_crop_threads > 0) {
    need(t.object_crops > 0, "train.object_crop_threads",
         "needs train.object_crops > 0 (the crops per step); object_crop_threads", t.object_crop_threads);
    need(t.delta_first == 0 && t.delta_second == 0, "train.object_crop_threads",
         "needs train.delta_first = train.delta_second = 0 (the network's pose loss would train the encoder "
         "the "
         "thread trains); object_crop_threads",
         t.object_crop_threads);
    need(!t.deterministic, "train.object_crop_threads",
         "cannot run in train.deterministic mode (the crop steps "
         "done depend on the clock); object_crop_threads",
         t.object_crop_threads);
  }
  need(t.pixel_seg_weight >= 0, "train.pixel_seg_weight", "expected >= 0", t.pixel_seg_weight);
  need(t.precise_bn_batches >= 0 && t.precise_bn_batches <= kMaxPreciseBnBatches, "train.precise_bn_batches",
       "expected 0.." + std::to_string(kMaxPreciseBnBatches), t.precise_bn_batches);
  need(t.grad_norm_every >= 0, "train.grad_norm_every", "expected >= 0", t.grad_norm_every);
  need(t.seed >= 0, "train.seed", "expected >= 0", t.seed);
  need(t.num_threads >= 0 && t.num_threads <= kMaxThreads, "train.num_threads",
       "expected 0.." + std::to_string(kMaxThreads) + " (0: all cores)", t.num_threads);
  need(t.log_every >= 1, "train.log_every", "expected >= 1", t.log_every);
  need(t.checkpoint_every >= 0, "train.checkpoint_every", "expected >= 0", t.checkpoint_every);
  need(t.keep_last >= 1, "train.keep_last", "expected >= 1", t.keep_last);
  need(t.max_steps >= 0, "train.max_steps", "expected >= 0", t.max_steps);
  need(t.max_minutes >= 0, "train.max_minutes", "expected >= 0", t.max_minutes);
  need(c.eval.every_epochs >= 0, "eval.every_epochs", "expected >= 0", c.eval.every_epochs);
  need(c.eval.max_frames >= 0, "eval.max_frames", "expected >= 0", c.eval.max_frames);
  need(c.eval.batch_size >= 1, "eval.batch_size", "expected >= 1", c.eval.batch_size);
  need(c.eval.auc_max_threshold > 0, "eval.auc_max_threshold", "expected > 0", c.eval.auc_max_threshold);
  need(c.eval.icp_iterations >= 0 && c.eval.icp_iterations <= 1000, "eval.icp_iterations", "expected 0..1000",
       c.eval.icp_iterations);
  need(c.eval.icp_max_distance >= 0.004 && c.eval.icp_max_distance <= 1.0, "eval.icp_max_distance",
       "expected 0.004..1 (metres)", c.eval.icp_max_distance);
  need(nn::kgpose::find_pose_solver(c.eval.pose_solver).has_value(), "eval.pose_solver",
       std::string("expected ") + nn::kgpose::pose_solver_choices(), "'" + c.eval.pose_solver + "'");
  need(c.data.image_height % 8 == 0 && c.data.image_width % 8 == 0, "data.image_height/image_width",
       "expected multiples of 8 (the RGB branch's stride)",
       std::to_string(c.data.image_height) + "x" + std::to_string(c.data.image_width));
  // The network's own checks (point counts per level against k, widths, the sparse graph's size).
  try {
    net_config(c).validate();
  } catch (const Error& e) {
    KG_FAIL(prefix, "model/data: ", e.what());
  }
}

std::string config_to_yaml(const Config& cfg) {
  Config copy = cfg;
  std::vector<Field> fs = fields(copy);
  YAML::Emitter out;
  out << YAML::BeginMap;
  std::string section;
  for (const Field& f : fs) {
    const std::string sec = f.key.substr(0, f.key.find('.'));
    if (sec != section) {
      if (!section.empty()) out << YAML::EndMap;
      section = sec;
      out << YAML::Key << sec << YAML::Value << YAML::BeginMap;
    }
    out << YAML::Key << leaf_of(f.key) << YAML::Value;
    std::visit(
        [&](auto* p) {
          using T = std::remove_pointer_t<decltype(p)>;
          if constexpr (std::is_same_v<T, std::string>)
            out << YAML::DoubleQuoted << *p;
          else if constexpr (std::is_same_v<T, bool>)
            out << (*p ? "true" : "false");
          else if constexpr (std::is_same_v<T, int64_t>)
            out << std::to_string(*p);
          else if constexpr (std::is_same_v<T, double>)
            out << fmt_double(*p);
          else {
            out << YAML::Flow << YAML::BeginSeq;
            for (int64_t v : *p) out << std::to_string(v);
            out << YAML::EndSeq;
          }
        },
        f.ptr);
    out << YAML::Comment(f.doc);
  }
  if (!section.empty()) out << YAML::EndMap;
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

bool operator==(const Config& a, const Config& b) {
  Config ca = a, cb = b;
  std::vector<Field> fa = fields(ca), fb = fields(cb);
  for (size_t i = 0; i < fa.size(); ++i) {
    const bool same = std::visit(
        [&](auto* p) {
          using P = decltype(p);
          return *p == *std::get<P>(fb[i].ptr);
        },
        fa[i].ptr);
    if (!same) return false;
  }
  return true;
}

double loss_delta(const TrainConfig& t, int64_t epoch) {
  return static_cast<double>(epoch) < t.delta_switch * static_cast<double>(t.epochs) ? t.delta_first
                                                                                     : t.delta_second;
}

}  // namespace kg::model
