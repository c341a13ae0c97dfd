#include "lbmpc/safetensors.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

namespace lbmpc {

namespace {

using Json = nlohmann::json;

[[noreturn]] void fail(const std::string& path, const std::string& problem) {
  throw FileFormatError("invalid safetensors file '" + path + "': " + problem);
}

bool host_is_little_endian() {
  const std::uint16_t probe = 1;
  unsigned char first = 0;
  std::memcpy(&first, &probe, 1);
  return first == 1;
}

std::string shape_string(const std::vector<std::int64_t>& shape) {
  std::ostringstream s;
  s << "[";
  for (std::size_t k = 0; k < shape.size(); ++k) s << (k ? ", " : "") << shape[k];
  s << "]";
  return s.str();
}

std::vector<unsigned char> read_whole_file(const std::string& path) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status)) {
    throw FileOpenError("cannot open '" + path + "': no such file", true);
  }
  if (std::filesystem::is_directory(status)) throw FileOpenError("cannot open '" + path + "': is a directory", false);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileOpenError("cannot open '" + path + "' for reading (permission denied or unreadable)", false);
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) throw FileOpenError("cannot determine the size of '" + path + "'", false);
  in.seekg(0, std::ios::beg);
  std::vector<unsigned char> bytes(static_cast<std::size_t>(size));
  if (size > 0 && !in.read(reinterpret_cast<char*>(bytes.data()), size)) {
    throw FileOpenError("cannot read '" + path + "'", false);
  }
  return bytes;
}

std::uint64_t read_u64_le(const unsigned char* p) {
  std::uint64_t v = 0;
  for (int k = 7; k >= 0; --k) v = (v << 8) | p[k];
  return v;
}

struct TensorEntry {
  std::string name;
  std::uint64_t begin = 0, end = 0;
};

SafetensorsTensor parse_tensor_entry(const std::string& path, const std::string& name, const Json& entry,
                                     TensorEntry& range) {
  if (!entry.is_object()) fail(path, "entry '" + name + "' is not a JSON object");
  for (const auto& item : entry.items()) {
    if (item.key() != "dtype" && item.key() != "shape" && item.key() != "data_offsets") {
      fail(path, "tensor '" + name + "' has an unknown field '" + item.key() + "'");
    }
  }
  if (!entry.contains("dtype") || !entry.contains("shape") || !entry.contains("data_offsets")) {
    fail(path, "tensor '" + name + "' lacks one of the fields dtype, shape, data_offsets");
  }
  const Json& dtype = entry.at("dtype");
  if (!dtype.is_string()) fail(path, "tensor '" + name + "': dtype is not a string");
  SafetensorsTensor tensor;
  tensor.dtype = dtype.get<std::string>();
  const std::size_t element_size = safetensors_dtype_size(tensor.dtype);
  if (element_size == 0) fail(path, "tensor '" + name + "' has an unknown dtype '" + tensor.dtype + "'");

  const Json& shape = entry.at("shape");
  if (!shape.is_array()) fail(path, "tensor '" + name + "': shape is not an array");
  // Element count with overflow guard: any product beyond 2^62 cannot fit a file anyway.
  std::uint64_t count = 1;
  constexpr std::uint64_t kCountLimit = std::uint64_t{1} << 62;
  for (const Json& dim : shape) {
    if (!dim.is_number_unsigned()) fail(path, "tensor '" + name + "': shape entries must be non-negative integers");
    const std::uint64_t d = dim.get<std::uint64_t>();
    if (d > kCountLimit || (d != 0 && count > kCountLimit / d)) fail(path, "tensor '" + name + "': shape too large");
    count *= d;
    tensor.shape.push_back(static_cast<std::int64_t>(d));
  }
  const Json& offsets = entry.at("data_offsets");
  if (!offsets.is_array() || offsets.size() != 2 || !offsets[0].is_number_unsigned() ||
      !offsets[1].is_number_unsigned()) {
    fail(path, "tensor '" + name + "': data_offsets must be two non-negative integers [begin, end]");
  }
  range.name = name;
  range.begin = offsets[0].get<std::uint64_t>();
  range.end = offsets[1].get<std::uint64_t>();
  if (range.end < range.begin) {
    fail(path, "tensor '" + name + "': data_offsets [" + std::to_string(range.begin) + ", " +
                   std::to_string(range.end) + ") end before they begin");
  }
  if (count > kCountLimit / element_size || range.end - range.begin != count * element_size) {
    fail(path, "tensor '" + name + "': shape " + shape_string(tensor.shape) + " of " + tensor.dtype + " needs " +
                   std::to_string(count * element_size) + " bytes but data_offsets [" + std::to_string(range.begin) +
                   ", " + std::to_string(range.end) + ") hold " + std::to_string(range.end - range.begin));
  }
  return tensor;
}

}  // namespace

std::int64_t SafetensorsTensor::element_count() const {
  std::int64_t n = 1;
  for (std::int64_t d : shape) n *= d;
  return n;
}

std::size_t safetensors_dtype_size(const std::string& dtype) {
  static const std::map<std::string, std::size_t> sizes = {
      {"BOOL", 1}, {"U8", 1},  {"I8", 1},  {"F8_E4M3", 1}, {"F8_E5M2", 1}, {"I16", 2}, {"U16", 2}, {"F16", 2},
      {"BF16", 2}, {"I32", 4}, {"U32", 4}, {"F32", 4},     {"F64", 8},     {"I64", 8}, {"U64", 8}};
  const auto it = sizes.find(dtype);
  return it == sizes.end() ? 0 : it->second;
}

SafetensorsFile SafetensorsFile::read(const std::string& path) {
  const std::vector<unsigned char> bytes = read_whole_file(path);
  const std::uint64_t file_size = bytes.size();
  if (file_size < 8) {
    fail(path, "truncated: " + std::to_string(file_size) + " bytes, shorter than the 8-byte header length");
  }
  const std::uint64_t header_size = read_u64_le(bytes.data());
  if (header_size > kSafetensorsMaxHeaderBytes) {
    fail(path, "header length " + std::to_string(header_size) + " is absurdly large (limit " +
                   std::to_string(kSafetensorsMaxHeaderBytes) + " bytes)");
  }
  if (header_size > file_size - 8) {
    fail(path, "header length " + std::to_string(header_size) + " extends beyond the end of the file (" +
                   std::to_string(file_size) + " bytes): truncated or corrupt");
  }
  if (header_size < 2) fail(path, "header length " + std::to_string(header_size) + " is too small for a JSON object");

  Json header;
  try {
    header = Json::parse(bytes.begin() + 8, bytes.begin() + 8 + static_cast<std::ptrdiff_t>(header_size));
  } catch (const Json::exception& e) {
    fail(path, std::string("invalid JSON header: ") + e.what());
  }
  if (!header.is_object()) fail(path, "the JSON header is not an object");

  SafetensorsFile file;
  file.path_ = path;
  std::vector<TensorEntry> ranges;
  for (const auto& item : header.items()) {
    if (item.key() == "__metadata__") {
      if (!item.value().is_object()) fail(path, "__metadata__ is not a JSON object");
      for (const auto& meta : item.value().items()) {
        if (!meta.value().is_string()) fail(path, "__metadata__ value of '" + meta.key() + "' is not a string");
        file.metadata_[meta.key()] = meta.value().get<std::string>();
      }
      continue;
    }
    TensorEntry range;
    file.tensors_[item.key()] = parse_tensor_entry(path, item.key(), item.value(), range);
    ranges.push_back(range);
  }

  const std::uint64_t data_size = file_size - 8 - header_size;
  for (const TensorEntry& r : ranges) {
    if (r.end > data_size) {
      fail(path, "tensor '" + r.name + "': data_offsets [" + std::to_string(r.begin) + ", " + std::to_string(r.end) +
                     ") exceed the " + std::to_string(data_size) +
                     "-byte data section (file truncated or offsets out of range)");
    }
  }
  std::sort(ranges.begin(), ranges.end(), [](const TensorEntry& a, const TensorEntry& b) {
    return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
  });
  std::uint64_t covered = 0;
  for (std::size_t k = 0; k < ranges.size(); ++k) {
    if (k > 0 && ranges[k].begin < ranges[k - 1].end) {
      fail(path, "tensors '" + ranges[k - 1].name + "' and '" + ranges[k].name + "' overlap in the data section");
    }
    if (ranges[k].begin != covered) {
      fail(path, "the data section has unused bytes [" + std::to_string(covered) + ", " +
                     std::to_string(ranges[k].begin) + ") before tensor '" + ranges[k].name + "'");
    }
    covered = ranges[k].end;
  }
  if (covered != data_size) {
    fail(path, "the data section has " + std::to_string(data_size - covered) +
                   " trailing bytes after the last tensor");
  }

  const unsigned char* data = bytes.data() + 8 + header_size;
  for (const TensorEntry& r : ranges) file.tensors_[r.name].bytes.assign(data + r.begin, data + r.end);
  return file;
}

const std::string& SafetensorsFile::metadata_value(const std::string& key) const {
  const auto it = metadata_.find(key);
  if (it == metadata_.end()) fail(path_, "__metadata__ lacks the key '" + key + "'");
  return it->second;
}

std::vector<double> SafetensorsFile::real_tensor(const std::string& name,
                                                const std::vector<std::int64_t>& expected_shape,
                                                const std::string& dtype) const {
  const auto it = tensors_.find(name);
  if (it == tensors_.end()) fail(path_, "missing tensor '" + name + "'");
  const SafetensorsTensor& t = it->second;
  if (t.dtype != dtype) fail(path_, "tensor '" + name + "' has dtype " + t.dtype + ", expected " + dtype);
  if (dtype != "F32" && dtype != "F64") throw std::invalid_argument("real_tensor: dtype must be F32 or F64");
  if (t.shape != expected_shape) {
    fail(path_, "tensor '" + name + "' has shape " + shape_string(t.shape) + ", expected " +
                    shape_string(expected_shape) + " from the metadata");
  }
  const std::size_t size = safetensors_dtype_size(dtype);
  const bool swap = !host_is_little_endian();
  std::vector<double> values(static_cast<std::size_t>(t.element_count()));
  for (std::size_t k = 0; k < values.size(); ++k) {
    unsigned char b[8];
    std::memcpy(b, t.bytes.data() + size * k, size);
    if (swap) std::reverse(b, b + size);
    if (size == 4) {
      float f = 0;
      std::memcpy(&f, b, 4);
      values[k] = f;
    } else {
      std::memcpy(&values[k], b, 8);
    }
    if (!std::isfinite(values[k])) {
      std::ostringstream s;
      s << "tensor '" << name << "' holds a non-finite value (" << values[k] << ") at flat index " << k;
      fail(path_, s.str());
    }
  }
  return values;
}

SafetensorsTensor make_real_tensor(const std::vector<std::int64_t>& shape, const std::vector<double>& values,
                                   const std::string& dtype) {
  SafetensorsTensor t;
  t.dtype = dtype;
  t.shape = shape;
  if (dtype != "F32" && dtype != "F64") throw std::invalid_argument("make_real_tensor: dtype must be F32 or F64");
  if (static_cast<std::int64_t>(values.size()) != t.element_count()) {
    throw std::invalid_argument("make_real_tensor: shape " + shape_string(shape) + " needs " +
                                std::to_string(t.element_count()) + " values, got " + std::to_string(values.size()));
  }
  const std::size_t size = safetensors_dtype_size(dtype);
  const bool swap = !host_is_little_endian();
  t.bytes.resize(size * values.size());
  for (std::size_t k = 0; k < values.size(); ++k) {
    unsigned char* b = t.bytes.data() + size * k;
    if (size == 4) {
      const float f = static_cast<float>(values[k]);
      std::memcpy(b, &f, 4);
    } else {
      std::memcpy(b, &values[k], 8);
    }
    if (swap) std::reverse(b, b + size);
  }
  return t;
}

void write_safetensors(const std::string& path, const std::map<std::string, SafetensorsTensor>& tensors,
                       const std::map<std::string, std::string>& metadata) {
  Json header = Json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  std::uint64_t offset = 0;
  for (const auto& [name, t] : tensors) {
    const std::size_t element_size = safetensors_dtype_size(t.dtype);
    if (element_size == 0) throw std::invalid_argument("write_safetensors: tensor '" + name + "': unknown dtype");
    if (t.bytes.size() != static_cast<std::size_t>(t.element_count()) * element_size) {
      throw std::invalid_argument("write_safetensors: tensor '" + name + "': byte count does not fit its shape");
    }
    header[name] = {{"dtype", t.dtype}, {"shape", t.shape}, {"data_offsets", {offset, offset + t.bytes.size()}}};
    offset += t.bytes.size();
  }
  std::string text = header.dump();
  text.append((8 - text.size() % 8) % 8, ' ');
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw FileOpenError("cannot open '" + path + "' for writing", false);
  unsigned char length[8];
  std::uint64_t n = text.size();
  for (int k = 0; k < 8; ++k, n >>= 8) length[k] = static_cast<unsigned char>(n & 0xff);
  out.write(reinterpret_cast<const char*>(length), 8);
  out.write(text.data(), static_cast<std::streamsize>(text.size()));
  for (const auto& entry : tensors) {
    out.write(reinterpret_cast<const char*>(entry.second.bytes.data()),
              static_cast<std::streamsize>(entry.second.bytes.size()));
  }
  if (!out) throw FileOpenError("cannot write '" + path + "'", false);
}

}  // namespace lbmpc
