// Dtype dispatch for op implementations: visit_dtype(t, []<class T>() {...}) calls the lambda with the C++
// element type of t. Internal to core/ops.
#pragma once

#include "core/check.h"
#include "core/dtype.h"

namespace kg::detail {

template <typename F>
decltype(auto) visit_dtype(DType t, F&& f) {
  switch (t) {
    case DType::f32: return f.template operator()<float>();
    case DType::f64: return f.template operator()<double>();
    case DType::i32: return f.template operator()<int32_t>();
    case DType::i64: return f.template operator()<int64_t>();
    case DType::u8: return f.template operator()<uint8_t>();
    case DType::b8: return f.template operator()<bool>();
  }
  KG_FAIL("unknown dtype");
}

/// Only f32 and f64 (the differentiable types); `op` names the caller in the error.
template <typename F>
decltype(auto) visit_float(DType t, const char* op, F&& f) {
  if (t == DType::f32) return f.template operator()<float>();
  KG_CHECK(t == DType::f64, op, ": expected a f32 or f64 tensor, got ", dtype_name(t));
  return f.template operator()<double>();
}

}  // namespace kg::detail
