// safetensors reader/writer with strict validation (every error names the source and the tensor).
#include "core/serialize.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstring>
#include <fstream>

#include "core/atomic_file.h"

namespace kg {
namespace {

const char* st_dtype(DType t) {
  switch (t) {
    case DType::f32: return "F32";
    case DType::f64: return "F64";
    case DType::i32: return "I32";
    case DType::i64: return "I64";
    case DType::u8: return "U8";
    case DType::b8: return "BOOL";
  }
  return "?";
}

bool parse_st_dtype(const std::string& s, DType* out) {
  static const std::pair<const char*, DType> table[] = {{"F32", DType::f32}, {"F64", DType::f64},
                                                        {"I32", DType::i32}, {"I64", DType::i64},
                                                        {"U8", DType::u8},   {"BOOL", DType::b8}};
  for (const auto& [name, t] : table)
    if (s == name) {
      *out = t;
      return true;
    }
  return false;
}

}  // namespace

std::string safetensors_bytes(const TensorMap& tensors, const MetadataMap& metadata) {
  nlohmann::json header = nlohmann::json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  size_t offset = 0;
  std::vector<Tensor> contig;
  for (const auto& [name, t] : tensors) {
    KG_CHECK(name != "__metadata__", "safetensors: a tensor may not be named __metadata__");
    KG_CHECK(t.defined(), "safetensors: tensor '", name, "' is undefined");
    const size_t nbytes = static_cast<size_t>(t.numel()) * size_of(t.dtype());
    header[name] = {
        {"dtype", st_dtype(t.dtype())}, {"shape", t.shape()}, {"data_offsets", {offset, offset + nbytes}}};
    offset += nbytes;
    contig.push_back(t.detach().contiguous());
  }
  std::string h = header.dump();
  h.append((8 - h.size() % 8) % 8, ' ');  // pad so the data starts 8-byte aligned, as the format recommends
  std::string out(8, '\0');
  const uint64_t hlen = h.size();
  std::memcpy(out.data(), &hlen, 8);  // x86-64 is little-endian
  out += h;
  out.reserve(out.size() + offset);
  for (const Tensor& t : contig)
    out.append(static_cast<const char*>(t.raw_data()), static_cast<size_t>(t.numel()) * size_of(t.dtype()));
  return out;
}

TensorMap parse_safetensors(const std::string& bytes, const std::string& src, MetadataMap* metadata) {
  KG_CHECK(bytes.size() >= 8, src, ": not a safetensors file (", bytes.size(),
           " bytes, truncated header length)");
  uint64_t hlen = 0;
  std::memcpy(&hlen, bytes.data(), 8);
  KG_CHECK(hlen <= bytes.size() - 8, src, ": header length ", hlen, " exceeds the file size ", bytes.size(),
           " (truncated or not a safetensors file)");
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(bytes.begin() + 8, bytes.begin() + 8 + static_cast<std::ptrdiff_t>(hlen));
  } catch (const std::exception& e) {
    KG_FAIL(src, ": header is not valid JSON: ", e.what());
  }
  KG_CHECK(header.is_object(), src, ": header must be a JSON object");
  const size_t data_size = bytes.size() - 8 - hlen;
  const char* data = bytes.data() + 8 + hlen;
  TensorMap out;
  std::vector<std::pair<size_t, size_t>> ranges;
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& name = it.key();
    const nlohmann::json& e = it.value();
    if (name == "__metadata__") {
      KG_CHECK(e.is_object(), src, ": __metadata__ must be an object of strings");
      if (metadata)
        for (auto m = e.begin(); m != e.end(); ++m) {
          KG_CHECK(m.value().is_string(), src, ": __metadata__ value '", m.key(), "' is not a string");
          (*metadata)[m.key()] = m.value().get<std::string>();
        }
      continue;
    }
    KG_CHECK(e.is_object() && e.contains("dtype") && e.contains("shape") && e.contains("data_offsets"), src,
             ": entry '", name, "' needs dtype, shape and data_offsets");
    DType dt{};
    KG_CHECK(e["dtype"].is_string() && parse_st_dtype(e["dtype"].get<std::string>(), &dt), src, ": tensor '",
             name, "' has unsupported dtype ", e["dtype"].dump(),
             " (expected F32, F64, I32, I64, U8 or BOOL)");
    KG_CHECK(e["shape"].is_array(), src, ": tensor '", name, "' shape is not an array");
    Shape shape;
    for (const auto& d : e["shape"]) {
      KG_CHECK(d.is_number_integer() && d.get<int64_t>() >= 0, src, ": tensor '", name, "' has a bad shape ",
               e["shape"].dump());
      shape.push_back(d.get<int64_t>());
    }
    const auto& off = e["data_offsets"];
    KG_CHECK(off.is_array() && off.size() == 2 && off[0].is_number_unsigned() && off[1].is_number_unsigned(),
             src, ": tensor '", name, "' data_offsets must be [begin, end]");
    const size_t b = off[0].get<size_t>(), en = off[1].get<size_t>();
    const size_t want = static_cast<size_t>(numel_of(shape)) * size_of(dt);
    KG_CHECK(b <= en && en <= data_size, src, ": tensor '", name, "' data [", b, ", ", en,
             ") lies outside the data section of ", data_size, " bytes (truncated file?)");
    KG_CHECK(en - b == want, src, ": tensor '", name, "' has ", en - b, " bytes but shape ", shape_str(shape),
             " of ", st_dtype(dt), " needs ", want);
    ranges.emplace_back(b, en);
    Tensor t = empty(shape, dt);
    if (want) std::memcpy(t.raw_data(), data + b, want);
    out.emplace(name, std::move(t));
  }
  std::sort(ranges.begin(), ranges.end());
  for (size_t i = 1; i < ranges.size(); ++i)
    KG_CHECK(ranges[i].first >= ranges[i - 1].second || ranges[i].first == ranges[i].second, src,
             ": tensor data ranges overlap");
  return out;
}

void save_safetensors(const std::filesystem::path& path, const TensorMap& tensors,
                      const MetadataMap& metadata) {
  const std::string bytes = safetensors_bytes(tensors, metadata);
  write_atomically(path, [&](const std::filesystem::path& tmp) {
    std::ofstream f(tmp, std::ios::binary);
    KG_CHECK(f, "cannot open ", tmp, " for writing");
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    f.close();
    KG_CHECK(f, "write error on ", tmp);
  });
}

TensorMap load_safetensors(const std::filesystem::path& path, MetadataMap* metadata) {
  return parse_safetensors(read_text_file(path), path.string(), metadata);
}

}  // namespace kg
