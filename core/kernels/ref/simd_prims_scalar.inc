// One-lane "vector" primitives so that simd_pack.inc also provides the scalar packing routines (same code,
// no ISA flags). Included inside an anonymous namespace of ref/pack_scalar.cpp only.

using vf = float;
constexpr int64_t kW = 1;
inline vf vset1(float s) { return s; }
inline vf vloadu(const float* p) { return *p; }
inline void vstoreu(float* p, vf v) { *p = v; }
inline vf vload_n(const float* p, int64_t n) { return n > 0 ? *p : 0.f; }
inline void vstore_n(float* p, vf v, int64_t n) {
  if (n > 0) *p = v;
}
inline vf vgather(const float* base, int64_t) { return *base; }
inline vf vgather_n(const float* base, int64_t, int64_t n) { return n > 0 ? *base : 0.f; }
inline vf vgather_idx(const float* base, const int32_t* idx) { return base[*idx]; }
inline vf vgather_idx_n(const float* base, const int32_t* idx, int64_t n) { return n > 0 ? base[*idx] : 0.f; }
