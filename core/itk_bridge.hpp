#pragma once
// The boundary to ITK, in plain C++ types. ITK ships its own copy of Eigen, which cannot share
// a translation unit with the system Eigen the rest of lungplan uses, so itk_bridge.cpp is the
// only file that includes ITK headers and io.cpp (Eigen side) talks to it through this header.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace lungplan::io::bridge {

struct Geometry {
  std::array<std::int64_t, 3> size{0, 0, 0};
  std::array<double, 3> spacing{1, 1, 1};
  std::array<double, 3> origin{0, 0, 0};
  std::array<double, 9> direction{1, 0, 0, 0, 1, 0, 0, 0, 1};  // row-major; column d = axis d
};

enum class Type { u8, i16, f32 };

// Reads a single-file volume's header; `format` receives "NIfTI", "NRRD", "MetaImage", ...
Geometry read_header(const std::string& path, std::string* format);
// Reads its voxels converted to `type` (CT: rounded and clamped to int16; u8: values outside
// the integers 0..255 set *out_of_range).
void read_voxels(const std::string& path, Type type, void* buffer, std::size_t count, bool* out_of_range);
void write_volume(const std::string& path, const Geometry& g, Type type, const void* data);
bool can_read(const std::string& path);

}  // namespace lungplan::io::bridge
