// The Python module `kgpose` (pybind11): a trained model on RGB-D frames held in NumPy arrays, and the
// YCB-Video protocol's scoring of a BOP results CSV. kg::Error becomes kgpose.Error (a RuntimeError) with the
// same message.
//   m = kgpose.Model("run/checkpoints/best")
//   for d in m.predict(rgb, depth, K, depth_scale=10000.0): print(d["name"], d["R"], d["t"], d["score"])
//   report = kgpose.evaluate("predictions.csv", "data/ycb", "keyframe")
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/check.h"
#include "core/parallel.h"
#include "core/thread_limit.h"
#include "data/ycb_classes.h"
#include "eval/bop_csv.h"
#include "eval/bop_predictions.h"
#include "eval/dataset_gt.h"
#include "eval/infer_runner.h"
#include "eval/model_predict.h"
#include "eval/pose_metrics.h"
#include "eval/report.h"
#include "eval/scoring.h"
#include "model/net_factory.h"

namespace py = pybind11;

namespace {

// A C-contiguous array's data viewed as a cv::Mat without a copy (the array must outlive the Mat).
template <typename T>
cv::Mat view(const py::array_t<T, py::array::c_style>& a, int type) {
  return cv::Mat(static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1)), type,
                 const_cast<T*>(a.data()));  // read only: the pipeline copies what it changes
}

class Model {
 public:
  Model(const std::string& checkpoint, const std::vector<std::string>& overrides, const std::string& models)
      : m_(kg::model::load_model(checkpoint, overrides)),
        models_root_(models.empty() ? m_.config.data.root : models) {
    m_.net->eval();
    icp_ = kg::eval::icp_options(m_.config);
    if (icp_.iterations > 0)
      icp_models_ = kg::eval::icp_model_set(models_root_, m_.config.model.n_classes, icp_.iterations);
  }

  // rgb: uint8 (H, W, 3) RGB; depth: uint16 (H, W) raw units (metres = value / depth_scale) or float32 (H, W)
  // metres; K: (3, 3) intrinsics of that frame.
  py::list predict(const py::array& rgb_in, const py::array& depth_in, const py::array& K_in,
                   double depth_scale, int64_t min_points, uint64_t seed) const {
    const auto rgb = py::array_t<uint8_t, py::array::c_style>::ensure(rgb_in);
    KG_CHECK(rgb && rgb.ndim() == 3 && rgb.shape(2) == 3,
             "predict: rgb must be a uint8 array (H, W, 3) in RGB ", "order, got ", rgb_in.ndim(),
             " dimensions of dtype ", std::string(py::str(rgb_in.dtype())));
    const int64_t H = rgb.shape(0), W = rgb.shape(1);
    KG_CHECK(depth_in.ndim() == 2 && depth_in.shape(0) == H && depth_in.shape(1) == W,
             "predict: depth must be (H, W) = (", H, ", ", W, ") like rgb, got ", depth_in.ndim(),
             " dimensions");
    const auto K = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(K_in);
    KG_CHECK(K && K.ndim() == 2 && K.shape(0) == 3 && K.shape(1) == 3, "predict: K must be a (3, 3) array");
    KG_CHECK(min_points >= 1, "predict: min_points must be >= 1, got ", min_points);
    Eigen::Matrix3d Km;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) Km(r, c) = K.at(r, c);
    KG_CHECK(Km.allFinite() && Km(0, 0) > 0 && Km(1, 1) > 0, "predict: K must be finite with fx, fy > 0");

    kg::eval::RgbdImages images;
    images.color_path = "<rgb array>";
    images.depth_path = "<depth array>";
    images.rgb = view(rgb, CV_8UC3);
    double scale = depth_scale;
    py::array_t<uint16_t, py::array::c_style>
        depth_raw;  // keeps a converted copy alive while images.depth views it
    if (py::isinstance<py::array_t<uint16_t>>(depth_in)) {
      KG_CHECK(depth_scale > 0, "predict: depth_scale must be > 0 (raw depth units per metre), got ",
               depth_scale);
      depth_raw = py::array_t<uint16_t, py::array::c_style>::ensure(depth_in);
      images.depth = view(depth_raw, CV_16UC1);
    } else {
      const auto d = py::array_t<float, py::array::c_style>::ensure(depth_in);
      KG_CHECK(d && py::isinstance<py::array_t<float>>(depth_in),
               "predict: depth must be uint16 (raw units, with depth_scale) or float32 (metres), got dtype ",
               std::string(py::str(depth_in.dtype())));
      // Metres to 0.1 mm units (YCB-Video's), the pipeline's uint16 depth; beyond 6.5 m is no depth.
      scale = 10000.0;
      images.depth = cv::Mat(static_cast<int>(H), static_cast<int>(W), CV_16UC1);
      const float* p = d.data();
      for (int64_t i = 0; i < H * W; ++i) {
        const double v = std::isfinite(p[i]) && p[i] > 0 ? std::lround(p[i] * scale) : 0;
        images.depth.at<uint16_t>(static_cast<int>(i / W), static_cast<int>(i % W)) =
            static_cast<uint16_t>(v > 65535 ? 0 : v);
      }
    }
    const kg::data::DatasetOptions opt =
        kg::eval::infer_dataset_options(m_.config, static_cast<int>(W), static_cast<int>(H), "the rgb array");
    kg::nn::kgpose::PredictOptions popt;
    popt.min_points = min_points;
    popt.solver = kg::nn::kgpose::parse_pose_solver(m_.config.eval.pose_solver);
    popt.model_keypoints = m_.net->model_keypoints();
    kg::eval::InferResult r;
    {
      py::gil_scoped_release release;
      r = kg::eval::infer_frame(*m_.net, images, Km, scale, opt, popt, seed, icp_, icp_models_);
    }
    py::list out;
    for (const kg::nn::kgpose::DetectedPose& d : r.detections) {
      py::array_t<double> R({3, 3}), t(3);
      for (int i = 0; i < 9; ++i) R.mutable_data()[i] = d.R[static_cast<size_t>(i)];
      for (int i = 0; i < 3; ++i) t.mutable_data()[i] = d.t[static_cast<size_t>(i)];
      py::dict o;
      o["class_id"] = d.cls;
      o["name"] = d.cls >= 1 && d.cls <= 21 ? std::string(kg::data::ycb_class_name(static_cast<int>(d.cls)))
                                            : "class_" + std::to_string(d.cls);
      o["R"] = R;
      o["t"] = t;
      o["score"] = d.score;
      o["num_points"] = d.num_points;
      out.append(o);
    }
    return out;
  }

  int64_t step() const { return m_.step; }
  std::string config_yaml() const { return kg::model::config_to_yaml(m_.config); }

 private:
  kg::model::LoadedModel m_;
  std::string models_root_;
  kg::eval::IcpOptions icp_;
  kg::eval::ModelSet icp_models_;
};

// The YCB-Video protocol's report (kgpose_eval's JSON) of a BOP results CSV against a dataset split, as a
// dict.
py::object evaluate(const std::string& predictions, const std::string& dataset, const std::string& split,
                    const std::string& protocol) {
  const kg::eval::SymmetricSet set = kg::eval::parse_symmetric_set(protocol);
  std::string text;
  {
    py::gil_scoped_release release;
    const kg::eval::DatasetGt gt = kg::eval::load_dataset_gt(dataset, split);
    const std::vector<kg::eval::BopEstimate> rows =
        kg::eval::read_bop_csv(predictions, kg::eval::read_options(gt, split));
    KG_CHECK(!rows.empty(), "evaluate: ", predictions, " holds no prediction row");
    const kg::eval::ModelSet models = kg::eval::load_model_set(gt.models, kg::eval::gt_class_ids(gt));
    const kg::eval::GroupedPredictions g = kg::eval::group_predictions(rows, gt);
    text = kg::eval::report_json(kg::eval::evaluate_frames(gt.gt, g.per_frame, models, set)).dump();
  }
  return py::module_::import("json").attr("loads")(text);
}

}  // namespace

PYBIND11_MODULE(kgpose, m) {
  m.doc() =
      "kgpose: KGpose 6D pose estimation (RGB-D, YCB-Video classes) and the YCB-Video protocol's scoring";
  py::register_exception<kg::Error>(m, "Error", PyExc_RuntimeError);
  py::class_<Model>(m, "Model", "A trained KGpose checkpoint in eval mode.")
      .def(py::init<const std::string&, const std::vector<std::string>&, const std::string&>(),
           py::arg("checkpoint"), py::arg("overrides") = std::vector<std::string>{},
           py::arg("models") = std::string(),
           "checkpoint: a checkpoint folder (run/checkpoints/best); overrides: config assignments as "
           "kgpose_eval's "
           "--set (e.g. 'eval.icp_iterations=0'); models: a dataset root with models/<class>/points.xyz for "
           "the "
           "ICP refinement (default: the config's data.root)")
      .def("predict", &Model::predict, py::arg("rgb"), py::arg("depth"), py::arg("K"),
           py::arg("depth_scale") = 10000.0, py::arg("min_points") = 1, py::arg("seed") = 0,
           "Poses of the objects in one frame: rgb uint8 (H, W, 3) RGB, depth uint16 (H, W) raw units with "
           "depth_scale units per metre (YCB-Video: 10000, most RGB-D cameras: 1000) or float32 metres, K "
           "(3, 3). "
           "Returns a list of dicts {class_id, name, R (3, 3) object-to-camera, t (3,) metres, score, "
           "num_points}.")
      .def_property_readonly("step", &Model::step, "the training step of the checkpoint")
      .def_property_readonly("config", &Model::config_yaml, "the model's config as YAML");
  m.def(
      "evaluate", &evaluate, py::arg("predictions"), py::arg("dataset"), py::arg("split") = "keyframe",
      py::arg("protocol") = "ycb",
      "Scores a BOP results CSV against a dataset split with the YCB-Video protocol (ADD-S, ADD(S) AUC; "
      "protocol 'ycb' or 'bop': which classes are symmetric). Returns kgpose_eval's JSON report as a dict.");
  m.def(
      "set_num_threads",
      [](int n) {
        kg::check_thread_count(n, "set_num_threads");
        if (n > 0) kg::set_num_threads(n);
      },
      py::arg("n"), "compute threads (0 leaves the default)");
}
