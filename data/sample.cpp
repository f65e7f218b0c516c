// Batch collation: concatenation of equally shaped per-sample buffers.
#include "data/sample.h"

#include "core/check.h"

namespace kg::data {

namespace {

template <typename T>
void append(std::vector<T>& dst, const std::vector<T>& src, size_t expect, const FrameId& id,
            const char* what) {
  KG_CHECK(src.size() == expect, "collate: frame ", id.rel(), " has ", src.size(), " values in ", what,
           ", the batch's first frame ", expect);
  dst.insert(dst.end(), src.begin(), src.end());
}

void append_table(IndexTable& dst, const IndexTable& src, const IndexTable& first, const FrameId& id,
                  const char* what) {
  KG_CHECK(src.rows == first.rows && src.cols == first.cols, "collate: frame ", id.rel(), " has table ", what,
           " of ", src.rows, "x", src.cols, ", the batch's first frame ", first.rows, "x", first.cols);
  dst.rows = src.rows;
  dst.cols = src.cols;
  dst.idx.insert(dst.idx.end(), src.idx.begin(), src.idx.end());
}

}  // namespace

Batch collate(std::vector<Sample>&& samples) {
  KG_CHECK(!samples.empty(), "collate: no sample");
  Batch b;
  const Sample& f = samples.front();
  b.size = static_cast<int64_t>(samples.size());
  b.height = f.height, b.width = f.width, b.num_points = f.num_points;
  Sample& d = b.data;
  d.height = f.height, d.width = f.width, d.num_points = f.num_points, d.factor_depth = f.factor_depth;
  // Record the first sample's sizes now: the loop below clears each sample (including f) once appended.
  std::vector<size_t> sz = {f.rgb.size(),    f.rgb_labels.size(),   f.points.size(),       f.choose.size(),
                            f.labels.size(), f.dense_points.size(), f.dense_nearest.size()};
  const NeighbourTables ft_shape = [&] {
    NeighbourTables t;
    for (int i = 0; i < 4; ++i) {
      t.cld_xyz[i].resize(f.tables.cld_xyz[i].size());
      t.cld_nei_idx[i].rows = f.tables.cld_nei_idx[i].rows,
      t.cld_nei_idx[i].cols = f.tables.cld_nei_idx[i].cols;
      t.cld_sub_idx[i].rows = f.tables.cld_sub_idx[i].rows,
      t.cld_sub_idx[i].cols = f.tables.cld_sub_idx[i].cols;
      t.cld_interp_idx[i].rows = f.tables.cld_interp_idx[i].rows,
      t.cld_interp_idx[i].cols = f.tables.cld_interp_idx[i].cols;
      t.r2p_ds_nei_idx[i].rows = f.tables.r2p_ds_nei_idx[i].rows,
      t.r2p_ds_nei_idx[i].cols = f.tables.r2p_ds_nei_idx[i].cols;
      t.p2r_ds_nei_idx[i].rows = f.tables.p2r_ds_nei_idx[i].rows,
      t.p2r_ds_nei_idx[i].cols = f.tables.p2r_ds_nei_idx[i].cols;
    }
    for (int j = 0; j < 3; ++j) {
      t.r2p_up_nei_idx[j].rows = f.tables.r2p_up_nei_idx[j].rows,
      t.r2p_up_nei_idx[j].cols = f.tables.r2p_up_nei_idx[j].cols;
      t.p2r_up_nei_idx[j].rows = f.tables.p2r_up_nei_idx[j].rows,
      t.p2r_up_nei_idx[j].cols = f.tables.p2r_up_nei_idx[j].cols;
    }
    return t;
  }();
  const PoseTargets& ft = f.targets;
  std::vector<size_t> tsz = {ft.RTs.size(),      ft.cls_ids.size(),      ft.kp_3ds.size(),
                             ft.ctr_3ds.size(),  ft.kp_targ_ofst.size(), ft.ctr_targ_ofst.size(),
                             ft.inst_idx.size(), ft.point_R.size(),      ft.point_t.size()};
  for (Sample& s : samples) {
    b.ids.push_back(s.id);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) b.K.push_back(s.K(r, c));
    append(d.rgb, s.rgb, sz[0], s.id, "rgb");
    append(d.rgb_labels, s.rgb_labels, sz[1], s.id, "rgb_labels");
    append(d.points, s.points, sz[2], s.id, "points");
    append(d.choose, s.choose, sz[3], s.id, "choose");
    append(d.labels, s.labels, sz[4], s.id, "labels");
    append(d.dense_points, s.dense_points, sz[5], s.id, "dense_points");
    append(d.dense_nearest, s.dense_nearest, sz[6], s.id, "dense_nearest");
    d.valid_depth_pixels += s.valid_depth_pixels;
    d.filled_depth_pixels += s.filled_depth_pixels;
    NeighbourTables& t = d.tables;
    const NeighbourTables& st = s.tables;
    for (int i = 0; i < 4; ++i) {
      append(t.cld_xyz[i], st.cld_xyz[i], ft_shape.cld_xyz[i].size(), s.id, "cld_xyz");
      t.n_points[i] = st.n_points[i];
      append_table(t.cld_nei_idx[i], st.cld_nei_idx[i], ft_shape.cld_nei_idx[i], s.id, "cld_nei_idx");
      append_table(t.cld_sub_idx[i], st.cld_sub_idx[i], ft_shape.cld_sub_idx[i], s.id, "cld_sub_idx");
      append_table(t.cld_interp_idx[i], st.cld_interp_idx[i], ft_shape.cld_interp_idx[i], s.id,
                   "cld_interp_idx");
      append_table(t.r2p_ds_nei_idx[i], st.r2p_ds_nei_idx[i], ft_shape.r2p_ds_nei_idx[i], s.id,
                   "r2p_ds_nei_idx");
      append_table(t.p2r_ds_nei_idx[i], st.p2r_ds_nei_idx[i], ft_shape.p2r_ds_nei_idx[i], s.id,
                   "p2r_ds_nei_idx");
    }
    for (int j = 0; j < 3; ++j) {
      append_table(t.r2p_up_nei_idx[j], st.r2p_up_nei_idx[j], ft_shape.r2p_up_nei_idx[j], s.id,
                   "r2p_up_nei_idx");
      append_table(t.p2r_up_nei_idx[j], st.p2r_up_nei_idx[j], ft_shape.p2r_up_nei_idx[j], s.id,
                   "p2r_up_nei_idx");
    }
    t.num_queries += st.num_queries;
    t.num_searches += st.num_searches;
    PoseTargets& g = d.targets;
    const PoseTargets& sg = s.targets;
    g.num_instances += sg.num_instances;
    append(g.RTs, sg.RTs, tsz[0], s.id, "RTs");
    append(g.cls_ids, sg.cls_ids, tsz[1], s.id, "cls_ids");
    append(g.kp_3ds, sg.kp_3ds, tsz[2], s.id, "kp_3ds");
    append(g.ctr_3ds, sg.ctr_3ds, tsz[3], s.id, "ctr_3ds");
    append(g.kp_targ_ofst, sg.kp_targ_ofst, tsz[4], s.id, "kp_targ_ofst");
    append(g.ctr_targ_ofst, sg.ctr_targ_ofst, tsz[5], s.id, "ctr_targ_ofst");
    append(g.inst_idx, sg.inst_idx, tsz[6], s.id, "inst_idx");
    append(g.point_R, sg.point_R, tsz[7], s.id, "point_R");
    append(g.point_t, sg.point_t, tsz[8], s.id, "point_t");
    s = Sample{};  // release the sample's memory as we go
  }
  return b;
}

}  // namespace kg::data
