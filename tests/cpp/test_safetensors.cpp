// The safetensors reader accepts well-formed files and rejects every malformed one with a FileFormatError or
// FileOpenError that names the file and the problem. Bad files are written byte by byte here.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>

#include "lbmpc/safetensors.hpp"
#include "temp_files.hpp"

namespace {

using lbmpc::FileFormatError;
using lbmpc::FileOpenError;
using lbmpc::SafetensorsFile;
using lbmpc::testing::safetensors_bytes;
using lbmpc::testing::TempDir;
using lbmpc::testing::u64_le;
using lbmpc::testing::write_bytes;

std::string float_bytes(std::initializer_list<float> values) {
  std::string s;
  for (float v : values) {
    char b[4];
    std::memcpy(b, &v, 4);
    s.append(b, 4);
  }
  return s;
}

// Reading `path` throws FileFormatError whose message names the file and contains `problem`.
void expect_format_error(const std::string& path, const std::string& problem) {
  try {
    SafetensorsFile::read(path);
    FAIL() << "no error for " << path;
  } catch (const FileFormatError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(path), std::string::npos) << message;
    EXPECT_NE(message.find(problem), std::string::npos) << message;
  }
}

const std::string kTwoTensors =
    R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
    R"("b":{"dtype":"F32","shape":[1,1],"data_offsets":[8,12]},)"
    R"("__metadata__":{"k":"v"}})";

TEST(Safetensors, ReadsAHandWrittenFile) {
  TempDir dir;
  const std::string path = dir.file("good.safetensors");
  write_bytes(path, safetensors_bytes(kTwoTensors, float_bytes({1.5f, -2.0f, 3.25f})));
  const SafetensorsFile file = SafetensorsFile::read(path);
  EXPECT_EQ(file.metadata().at("k"), "v");
  EXPECT_EQ(file.tensors().size(), 2u);
  EXPECT_EQ(file.real_tensor("a", {2}, "F32"), (std::vector<double>{1.5, -2.0}));
  EXPECT_EQ(file.real_tensor("b", {1, 1}, "F32"), (std::vector<double>{3.25}));
}

TEST(Safetensors, WriterOutputReadsBack) {
  TempDir dir;
  const std::string path = dir.file("written.safetensors");
  std::map<std::string, lbmpc::SafetensorsTensor> tensors;
  tensors["m"] = lbmpc::make_real_tensor({2, 3}, {1, 2, 3, 4, 5, 6}, "F32");
  tensors["v"] = lbmpc::make_real_tensor({2}, {0.1, -1e300}, "F64");
  lbmpc::write_safetensors(path, tensors, {{"a", "1"}, {"b", "text"}});
  const std::string bytes = lbmpc::testing::read_bytes(path);
  std::uint64_t header = 0;
  for (int k = 7; k >= 0; --k) {
    header = (header << 8) | static_cast<unsigned char>(bytes[static_cast<std::size_t>(k)]);
  }
  EXPECT_EQ(header % 8, 0u);                      // padded header
  EXPECT_EQ(bytes.size(), 8 + header + 24 + 16);  // no gap, no trailing bytes
  const SafetensorsFile file = SafetensorsFile::read(path);
  EXPECT_EQ(file.real_tensor("m", {2, 3}, "F32"), (std::vector<double>{1, 2, 3, 4, 5, 6}));
  EXPECT_EQ(file.real_tensor("v", {2}, "F64"), (std::vector<double>{0.1, -1e300}));
  EXPECT_EQ(file.metadata_value("b"), "text");
}

TEST(Safetensors, MissingFileIsAnOpenError) {
  TempDir dir;
  const std::string path = dir.file("absent.safetensors");
  try {
    SafetensorsFile::read(path);
    FAIL();
  } catch (const FileOpenError& e) {
    EXPECT_TRUE(e.not_found());
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos);
  }
}

TEST(Safetensors, DirectoryIsAnOpenError) {
  TempDir dir;
  std::filesystem::create_directories(dir.file("folder"));
  EXPECT_THROW(SafetensorsFile::read(dir.file("folder")), FileOpenError);
}

struct BadFile {
  const char* name;
  std::string (*bytes)();  ///< the whole file
  const char* problem;     ///< expected in the error message
};

class SafetensorsBadFile : public ::testing::TestWithParam<BadFile> {};

TEST_P(SafetensorsBadFile, ReadFailsNamingTheFileAndTheProblem) {
  TempDir dir;
  write_bytes(dir.file("bad.safetensors"), GetParam().bytes());
  expect_format_error(dir.file("bad.safetensors"), GetParam().problem);
}

INSTANTIATE_TEST_SUITE_P(
    Cases, SafetensorsBadFile,
    ::testing::Values(
        BadFile{"EmptyFileIsTruncated",
                []() -> std::string {
                  return "";
                },
                "truncated"},
        BadFile{"FileShorterThanTheLengthFieldIsTruncated",
                []() -> std::string {
                  return std::string("\x10\x00\x00", 3);
                },
                "truncated"},
        BadFile{"HeaderLengthBeyondTheFile",
                []() -> std::string {
                  return u64_le(5000) + "{}";
                },
                "extends beyond the end of the file"},
        BadFile{"AbsurdHeaderLength",
                []() -> std::string {
                  return u64_le(std::numeric_limits<std::uint64_t>::max()) + "{}";
                },
                "absurdly large"},
        BadFile{"InvalidJson",
                []() -> std::string {
                  return safetensors_bytes(R"({"a": {"dtype": "F32",)",
                                           "");
                },
                "invalid JSON"},
        BadFile{"HeaderThatIsNotAnObject",
                []() -> std::string {
                  return safetensors_bytes("[1, 2, 3]", "");
                },
                "not an object"},
        BadFile{"UnknownDtype",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F33","shape":[1],"data_offsets":[0,4]}})",
                                           float_bytes({1}));
                },
                "unknown dtype 'F33'"},
        BadFile{"ShapeThatDoesNotFitTheByteRange",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})",
                                           float_bytes({1, 2}));
                },
                "needs 12 bytes"},
        BadFile{"NegativeShapeEntry",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F32","shape":[-1],"data_offsets":[0,4]}})",
                                           float_bytes({1}));
                },
                "non-negative integers"},
        BadFile{"HugeShapeDoesNotOverflow",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F64","shape":[4294967296,4294967296,16],)"
                                           R"("data_offsets":[0,8]}})",
                                           float_bytes({1, 2}));
                },
                "shape too large"},
        BadFile{"OffsetsBeyondTheDataSection",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}})",
                                           float_bytes({1, 2}));
                },
                "exceed the 8-byte data section"},
        BadFile{"OffsetsThatEndBeforeTheyBegin",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F32","shape":[0],"data_offsets":[8,4]}})",
                                           float_bytes({1, 2}));
                },
                "end before they begin"},
        BadFile{"TruncatedTensorData",
                []() -> std::string {
                  const std::string full = safetensors_bytes(kTwoTensors, float_bytes({1, 2, 3}));
                  return full.substr(0, full.size() - 3);
                },
                "file truncated or offsets out of range"},
        BadFile{"OverlappingTensors",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                                           R"("b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}})",
                                           float_bytes({1, 2, 3}));
                },
                "overlap"},
        BadFile{"UnusedBytesBetweenTensors",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},)"
                                           R"("b":{"dtype":"F32","shape":[1],"data_offsets":[8,12]}})",
                                           float_bytes({1, 2, 3}));
                },
                "unused bytes"},
        BadFile{"TrailingBytesAfterTheLastTensor",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})",
                                           float_bytes({1, 2}));
                },
                "trailing bytes"},
        BadFile{"MetadataValueThatIsNotAString",
                []() -> std::string {
                  return safetensors_bytes(R"({"__metadata__":{"window":5}})",
                                           "");
                },
                "'window' is not a string"},
        BadFile{"UnknownFieldInATensorEntry",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4],"scale":2}})",
                                           float_bytes({1}));
                },
                "unknown field 'scale'"},
        BadFile{"MissingFieldInATensorEntry",
                []() -> std::string {
                  return safetensors_bytes(R"({"a":{"dtype":"F32","shape":[1]}})",
                                           float_bytes({1}));
                },
                "lacks one of the fields"}),
    [](const ::testing::TestParamInfo<BadFile>& info) { return std::string(info.param.name); });

// Value checks happen when a tensor is taken as real numbers.
void expect_value_error(const std::string& path, const std::string& name, std::vector<std::int64_t> shape,
                        const std::string& dtype, const std::string& problem) {
  const SafetensorsFile file = SafetensorsFile::read(path);
  try {
    file.real_tensor(name, shape, dtype);
    FAIL() << "no error";
  } catch (const FileFormatError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(path), std::string::npos) << message;
    EXPECT_NE(message.find(problem), std::string::npos) << message;
  }
}

TEST(Safetensors, NanValue) {
  TempDir dir;
  write_bytes(dir.file("f"), safetensors_bytes(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})",
                                               float_bytes({1.0f, std::nanf("")})));
  expect_value_error(dir.file("f"), "a", {2}, "F32", "non-finite value (nan) at flat index 1");
}

TEST(Safetensors, InfiniteValue) {
  TempDir dir;
  write_bytes(dir.file("f"), safetensors_bytes(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})",
                                               float_bytes({-std::numeric_limits<float>::infinity(), 1.0f})));
  expect_value_error(dir.file("f"), "a", {2}, "F32", "non-finite value (-inf) at flat index 0");
}

TEST(Safetensors, WrongShapeRequested) {
  TempDir dir;
  write_bytes(dir.file("f"), safetensors_bytes(kTwoTensors, float_bytes({1, 2, 3})));
  expect_value_error(dir.file("f"), "a", {1, 2}, "F32", "has shape [2], expected [1, 2]");
}

TEST(Safetensors, WrongDtypeRequested) {
  TempDir dir;
  write_bytes(dir.file("f"), safetensors_bytes(kTwoTensors, float_bytes({1, 2, 3})));
  expect_value_error(dir.file("f"), "a", {2}, "F64", "has dtype F32, expected F64");
}

TEST(Safetensors, MissingTensorRequested) {
  TempDir dir;
  write_bytes(dir.file("f"), safetensors_bytes(kTwoTensors, float_bytes({1, 2, 3})));
  expect_value_error(dir.file("f"), "c", {2}, "F32", "missing tensor 'c'");
}

}  // namespace
