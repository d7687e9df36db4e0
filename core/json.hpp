#pragma once
// JSON helpers: nlohmann::json with conversions for the project's small types.
#include <array>
#include <filesystem>
#include <optional>
#include <string>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

namespace nlohmann {
template <class T>
struct adl_serializer<std::optional<T>> {
  static void to_json(json& j, const std::optional<T>& v) {
    if (v)
      j = *v;
    else
      j = nullptr;
  }
  static void from_json(const json& j, std::optional<T>& v) {
    if (j.is_null())
      v.reset();
    else
      v = j.get<T>();
  }
};
}  // namespace nlohmann

namespace lungplan {
using json = nlohmann::json;

inline json to_json(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }
// Reads [x, y, z]; throws an input error naming `what` otherwise.
Eigen::Vector3d vec3_from_json(const json& j, const std::string& what);
// Parses a JSON file; errors name the file.
json read_json_file(const std::filesystem::path& path);
// Writes pretty JSON atomically.
void write_json_atomic(const std::filesystem::path& path, const json& j);
}  // namespace lungplan
