// Named-tensor files in the safetensors format (https://github.com/huggingface/safetensors, format only):
// an 8-byte little-endian header length, a JSON header {name: {dtype, shape, data_offsets}, "__metadata__":
// {str: str}}, then the raw little-endian data. The checkpoint format of kgpose and of converted PyTorch
// weights.
#pragma once

#include <filesystem>
#include <map>
#include <string>

#include "core/tensor.h"

namespace kg {

using TensorMap = std::map<std::string, Tensor>;
using MetadataMap = std::map<std::string, std::string>;

/// Writes tensors (any strides; stored contiguous) and string metadata atomically (temp + rename).
/// Supported dtypes: f32 (F32), f64 (F64), i32 (I32), i64 (I64), u8 (U8), b8 (BOOL). Throws kg::Error naming
/// the file on I/O failure.
void save_safetensors(const std::filesystem::path& path, const TensorMap& tensors,
                      const MetadataMap& metadata = {});

/// Reads every tensor of a safetensors file. Throws kg::Error naming the file and the problem for: a missing
/// or truncated file, a header that is not valid JSON or whose length exceeds the file, an unknown dtype,
/// data offsets out of range or inconsistent with the shape and dtype, overlapping tensors.
TensorMap load_safetensors(const std::filesystem::path& path, MetadataMap* metadata = nullptr);

/// Serialises to / parses from an in-memory buffer (what the file holds).
std::string safetensors_bytes(const TensorMap& tensors, const MetadataMap& metadata = {});
TensorMap parse_safetensors(const std::string& bytes, const std::string& source_name,
                            MetadataMap* metadata = nullptr);

}  // namespace kg
