#pragma once
// A small, strict reader and writer of the safetensors format: an 8-byte little-endian header length N, N bytes
// of JSON header ({name: {dtype, shape, data_offsets}, "__metadata__": {string: string}}), then the raw
// little-endian tensor bytes. Every structural rule is checked at read; errors name the file and the problem.
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace lbmpc {

/// The file cannot be opened or read (missing, a directory, permissions). Python: OSError / FileNotFoundError.
class FileOpenError : public std::runtime_error {
 public:
  FileOpenError(const std::string& message, bool not_found) : std::runtime_error(message), not_found_(not_found) {}
  bool not_found() const { return not_found_; }  ///< true if the file does not exist

 private:
  bool not_found_;
};

/// The file was read but its content is invalid (format, shapes, metadata, values). Python: ValueError.
class FileFormatError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// One tensor as stored: dtype name ("F32", "F64", "I64", ...), shape, and its raw little-endian bytes.
struct SafetensorsTensor {
  std::string dtype;
  std::vector<std::int64_t> shape;
  std::vector<unsigned char> bytes;
  std::int64_t element_count() const;  ///< product of shape (1 for a scalar)
};

/// Largest accepted JSON header [bytes] (the limit of the reference implementation).
constexpr std::uint64_t kSafetensorsMaxHeaderBytes = 100'000'000;

/// Bytes per element of a safetensors dtype name; 0 if the name is not a safetensors dtype.
std::size_t safetensors_dtype_size(const std::string& dtype);

/// Contents of one safetensors file, fully validated.
class SafetensorsFile {
 public:
  /// Reads and validates `path`. Throws FileOpenError (unreadable) or FileFormatError (invalid content).
  static SafetensorsFile read(const std::string& path);

  const std::string& path() const { return path_; }
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  const std::map<std::string, SafetensorsTensor>& tensors() const { return tensors_; }
  bool has_tensor(const std::string& name) const { return tensors_.count(name) != 0; }
  /// Metadata value of `key`; FileFormatError naming the file if absent.
  const std::string& metadata_value(const std::string& key) const;
  /// Tensor `name` (row-major) as doubles, checking that it exists, has `dtype` ("F32" or "F64"), the expected
  /// shape, and only finite values; FileFormatError naming the file and the tensor otherwise.
  std::vector<double> real_tensor(const std::string& name, const std::vector<std::int64_t>& expected_shape,
                                  const std::string& dtype) const;

 private:
  std::string path_;
  std::map<std::string, std::string> metadata_;
  std::map<std::string, SafetensorsTensor> tensors_;
};

/// Writes tensors and string metadata to `path` in safetensors layout (header padded to 8 bytes, tensors in name
/// order). Throws FileOpenError if the file cannot be written, std::invalid_argument for an inconsistent tensor.
void write_safetensors(const std::string& path, const std::map<std::string, SafetensorsTensor>& tensors,
                       const std::map<std::string, std::string>& metadata);

/// An F32 or F64 tensor of `shape` from row-major `values` (values.size() must equal the shape's product).
SafetensorsTensor make_real_tensor(const std::vector<std::int64_t>& shape, const std::vector<double>& values,
                                   const std::string& dtype);

}  // namespace lbmpc
