// LstmParameters: the weight file (safetensors written by lbmpc.learning.export), random parameters, shape checks.
#include <cmath>
#include <random>
#include <set>
#include <sstream>
#include <stdexcept>

#include "lbmpc/lstm.hpp"
#include "lbmpc/residual_model.hpp"
#include "lbmpc/safetensors.hpp"

namespace lbmpc {

namespace {

std::string layer_name(const char* kind, int layer) {
  return std::string("lstm.") + kind + "_l" + std::to_string(layer);
}

using RowMajorXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

Eigen::MatrixXf matrix_from_file(const SafetensorsFile& file, const std::string& name, Eigen::Index rows,
                                 Eigen::Index cols) {
  const std::vector<double> v = file.real_tensor(name, {rows, cols}, "F32");
  return Eigen::Map<const RowMajorXd>(v.data(), rows, cols).cast<float>();
}

Eigen::VectorXd vector_from_file(const SafetensorsFile& file, const std::string& name, Eigen::Index n,
                                 const std::string& dtype) {
  const std::vector<double> v = file.real_tensor(name, {n}, dtype);
  return Eigen::Map<const Eigen::VectorXd>(v.data(), n);
}

SafetensorsTensor tensor_from_matrix(const Eigen::MatrixXf& m) {
  const RowMajorXd rows = m.cast<double>();
  return make_real_tensor({m.rows(), m.cols()}, std::vector<double>(rows.data(), rows.data() + rows.size()), "F32");
}

SafetensorsTensor tensor_from_vector(const Eigen::VectorXd& v, const std::string& dtype) {
  return make_real_tensor({v.size()}, std::vector<double>(v.data(), v.data() + v.size()), dtype);
}

// A metadata value parsed completely by `parse` (std::stol / std::stod style), or FileFormatError naming it.
template <typename Parse>
auto parse_metadata(const SafetensorsFile& file, const std::string& key, Parse parse, const char* expected) {
  const std::string& text = file.metadata_value(key);
  std::size_t used = 0;
  decltype(parse(text, &used)) value{};
  try {
    value = parse(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != text.size() || !std::isfinite(static_cast<double>(value))) {
    throw FileFormatError("invalid safetensors file '" + file.path() + "': metadata '" + key + "' is not " +
                          expected + ": '" + text + "'");
  }
  return value;
}

int parse_int(const SafetensorsFile& file, const std::string& key) {
  const long value = parse_metadata(
      file, key, [](const std::string& t, std::size_t* used) { return std::stol(t, used); }, "an integer");
  if (value < -1000000 || value > 1000000) {
    throw FileFormatError("invalid safetensors file '" + file.path() + "': metadata '" + key + "' = " +
                          std::to_string(value) + " is out of range");
  }
  return static_cast<int>(value);
}

double parse_double(const SafetensorsFile& file, const std::string& key) {
  return parse_metadata(
      file, key, [](const std::string& t, std::size_t* used) { return std::stod(t, used); }, "a finite number");
}

}  // namespace

LstmParameters LstmParameters::read(const std::string& path) {
  const SafetensorsFile file = SafetensorsFile::read(path);
  const auto bad = [&](const std::string& problem) {
    return FileFormatError("invalid LSTM file '" + path + "': " + problem);
  };
  if (!file.metadata().count("format") || file.metadata_value("format") != kLstmFormatName) {
    throw bad(std::string("__metadata__ 'format' must be '") + kLstmFormatName +
              "' (written by lbmpc.learning.export)");
  }
  if (file.metadata_value("format_version") != kLstmFormatVersion) {
    throw bad("unsupported format_version '" + file.metadata_value("format_version") + "', expected " +
              kLstmFormatVersion);
  }
  LstmParameters p;
  LstmMetadata& m = p.meta;
  m.feature_set = file.metadata_value("feature_set");
  m.window = parse_int(file, "window");
  m.n_in = parse_int(file, "n_in");
  m.n_out = parse_int(file, "n_out");
  m.hidden = parse_int(file, "hidden");
  m.layers = parse_int(file, "layers");
  m.nx = parse_int(file, "nx");
  m.dt = parse_double(file, "dt");
  m.nominal_fingerprint = file.metadata_value("nominal_fingerprint");
  try {
    m.validate();
  } catch (const std::invalid_argument& e) {
    throw bad(std::string("metadata: ") + e.what());
  }

  std::set<std::string> expected = {"head.weight", "head.bias", "norm.x_mean", "norm.x_std", "norm.y_mean",
                                    "norm.y_std"};
  for (int l = 0; l < m.layers; ++l) {
    for (const char* kind : {"weight_ih", "weight_hh", "bias_ih", "bias_hh"}) expected.insert(layer_name(kind, l));
  }
  for (const std::string& name : expected) {
    if (!file.has_tensor(name)) throw bad("missing tensor '" + name + "'");
  }
  for (const auto& entry : file.tensors()) {
    if (!expected.count(entry.first)) {
      throw bad("unexpected tensor '" + entry.first + "' (the metadata says " + std::to_string(m.layers) +
                " layers)");
    }
  }

  const int h4 = 4 * m.hidden;
  for (int l = 0; l < m.layers; ++l) {
    p.weight_ih.push_back(matrix_from_file(file, layer_name("weight_ih", l), h4, l == 0 ? m.n_in : m.hidden));
    p.weight_hh.push_back(matrix_from_file(file, layer_name("weight_hh", l), h4, m.hidden));
    p.bias_ih.push_back(vector_from_file(file, layer_name("bias_ih", l), h4, "F32").cast<float>());
    p.bias_hh.push_back(vector_from_file(file, layer_name("bias_hh", l), h4, "F32").cast<float>());
  }
  p.head_weight = matrix_from_file(file, "head.weight", m.n_out, m.hidden);
  p.head_bias = vector_from_file(file, "head.bias", m.n_out, "F32").cast<float>();
  p.x_mean = vector_from_file(file, "norm.x_mean", m.n_in, "F64");
  p.x_std = vector_from_file(file, "norm.x_std", m.n_in, "F64");
  p.y_mean = vector_from_file(file, "norm.y_mean", m.n_out, "F64");
  p.y_std = vector_from_file(file, "norm.y_std", m.n_out, "F64");
  for (const auto& [name, stds] : {std::pair<const char*, const Eigen::VectorXd*>{"norm.x_std", &p.x_std},
                                   std::pair<const char*, const Eigen::VectorXd*>{"norm.y_std", &p.y_std}}) {
    if (stds->minCoeff() <= 0.0) {
      std::ostringstream s;
      s << "tensor '" << name << "' must be > 0 everywhere, got minimum " << stds->minCoeff();
      throw bad(s.str());
    }
  }
  return p;
}

void LstmParameters::write(const std::string& path) const {
  validate_shapes();
  const LstmMetadata& m = meta;
  std::map<std::string, SafetensorsTensor> tensors;
  for (int l = 0; l < m.layers; ++l) {
    const auto layer = static_cast<std::size_t>(l);
    tensors[layer_name("weight_ih", l)] = tensor_from_matrix(weight_ih[layer]);
    tensors[layer_name("weight_hh", l)] = tensor_from_matrix(weight_hh[layer]);
    const Eigen::VectorXf bias = bias_ih[layer] + bias_hh[layer];
    tensors[layer_name("bias_ih", l)] = tensor_from_vector(bias.cast<double>(), "F32");
    tensors[layer_name("bias_hh", l)] = tensor_from_vector(Eigen::VectorXd::Zero(bias.size()), "F32");
  }
  tensors["head.weight"] = tensor_from_matrix(head_weight);
  tensors["head.bias"] = tensor_from_vector(head_bias.cast<double>(), "F32");
  tensors["norm.x_mean"] = tensor_from_vector(x_mean, "F64");
  tensors["norm.x_std"] = tensor_from_vector(x_std, "F64");
  tensors["norm.y_mean"] = tensor_from_vector(y_mean, "F64");
  tensors["norm.y_std"] = tensor_from_vector(y_std, "F64");
  std::ostringstream dt;
  dt.precision(17);
  dt << m.dt;
  const std::map<std::string, std::string> metadata = {
      {"format", kLstmFormatName},       {"format_version", kLstmFormatVersion},
      {"feature_set", m.feature_set},    {"window", std::to_string(m.window)},
      {"n_in", std::to_string(m.n_in)},  {"n_out", std::to_string(m.n_out)},
      {"hidden", std::to_string(m.hidden)}, {"layers", std::to_string(m.layers)},
      {"nx", std::to_string(m.nx)},      {"dt", dt.str()},
      {"nominal_fingerprint", m.nominal_fingerprint}};
  write_safetensors(path, tensors, metadata);
}

LstmParameters LstmParameters::random(const LstmMetadata& meta, std::uint64_t seed, double output_scale) {
  if (!std::isfinite(output_scale) || output_scale <= 0.0) {
    throw std::invalid_argument("Lstm.random: output_scale: expected a finite value > 0, got " +
                                std::to_string(output_scale));
  }
  LstmParameters p;
  p.meta = meta;
  if (p.meta.n_in == 0) p.meta.n_in = FeatureLayout::of(meta.feature_set, meta.nx).width;
  if (p.meta.n_out == 0) p.meta.n_out = meta.nx;
  p.meta.validate();
  const LstmMetadata& m = p.meta;
  std::mt19937_64 rng(seed);
  const float bound = 1.0f / std::sqrt(static_cast<float>(m.hidden));
  std::uniform_real_distribution<float> weight(-bound, bound);
  const auto draw = [&](Eigen::Index rows, Eigen::Index cols) {
    Eigen::MatrixXf w(rows, cols);
    for (Eigen::Index k = 0; k < w.size(); ++k) w.data()[k] = weight(rng);
    return w;
  };
  for (int l = 0; l < m.layers; ++l) {
    p.weight_ih.push_back(draw(4 * m.hidden, l == 0 ? m.n_in : m.hidden));
    p.weight_hh.push_back(draw(4 * m.hidden, m.hidden));
    p.bias_ih.push_back(draw(4 * m.hidden, 1));
    p.bias_hh.push_back(Eigen::VectorXf::Zero(4 * m.hidden));
  }
  p.head_weight = draw(m.n_out, m.hidden);
  p.head_bias = draw(m.n_out, 1);
  std::normal_distribution<double> mean(0.0, 1.0);
  std::uniform_real_distribution<double> scale(0.5, 2.0);
  const auto stats = [&](int n, bool spread) {
    Eigen::VectorXd v(n);
    for (int k = 0; k < n; ++k) v(k) = spread ? scale(rng) : mean(rng);
    return v;
  };
  p.x_mean = stats(m.n_in, false);
  p.x_std = stats(m.n_in, true);
  p.y_mean = output_scale * stats(m.n_out, false);
  p.y_std = output_scale * stats(m.n_out, true);
  return p;
}

void LstmParameters::validate_shapes() const {
  meta.validate();
  const LstmMetadata& m = meta;
  const auto expect = [](const char* name, Eigen::Index rows, Eigen::Index cols, Eigen::Index want_rows,
                         Eigen::Index want_cols) {
    if (rows != want_rows || cols != want_cols) {
      throw std::invalid_argument(std::string("LstmParameters.") + name + ": expected shape (" +
                                  std::to_string(want_rows) + ", " + std::to_string(want_cols) + "), got (" +
                                  std::to_string(rows) + ", " + std::to_string(cols) + ")");
    }
  };
  const auto layers = static_cast<std::size_t>(m.layers);
  if (weight_ih.size() != layers || weight_hh.size() != layers || bias_ih.size() != layers ||
      bias_hh.size() != layers) {
    throw std::invalid_argument("LstmParameters: expected " + std::to_string(m.layers) +
                                " layers of weight_ih, weight_hh, bias_ih, bias_hh");
  }
  for (std::size_t l = 0; l < layers; ++l) {
    expect("weight_ih", weight_ih[l].rows(), weight_ih[l].cols(), 4 * m.hidden, l == 0 ? m.n_in : m.hidden);
    expect("weight_hh", weight_hh[l].rows(), weight_hh[l].cols(), 4 * m.hidden, m.hidden);
    expect("bias_ih", bias_ih[l].rows(), 1, 4 * m.hidden, 1);
    expect("bias_hh", bias_hh[l].rows(), 1, 4 * m.hidden, 1);
  }
  expect("head_weight", head_weight.rows(), head_weight.cols(), m.n_out, m.hidden);
  expect("head_bias", head_bias.rows(), 1, m.n_out, 1);
  expect("x_mean", x_mean.rows(), 1, m.n_in, 1);
  expect("x_std", x_std.rows(), 1, m.n_in, 1);
  expect("y_mean", y_mean.rows(), 1, m.n_out, 1);
  expect("y_std", y_std.rows(), 1, m.n_out, 1);
  if (x_std.minCoeff() <= 0.0 || y_std.minCoeff() <= 0.0) {
    throw std::invalid_argument("LstmParameters: x_std and y_std must be > 0 everywhere");
  }
}

}  // namespace lbmpc
