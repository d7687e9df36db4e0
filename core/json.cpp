#include "core/json.hpp"

#include "core/error.hpp"
#include "core/fs.hpp"

namespace lungplan {

Eigen::Vector3d vec3_from_json(const json& j, const std::string& what) {
  if (!j.is_array() || j.size() != 3 || !j[0].is_number() || !j[1].is_number() || !j[2].is_number())
    throw_input(what + " must be an array of three numbers, got " + j.dump());
  return {j[0].get<double>(), j[1].get<double>(), j[2].get<double>()};
}

json read_json_file(const std::filesystem::path& path) {
  const std::string text = fs::read_text(path);
  try {
    return json::parse(text);
  } catch (const json::exception& e) {  // syntax, and numbers beyond a double's range
    throw_input("'" + path.string() + "' is not valid JSON: " + e.what());
  }
}

void write_json_atomic(const std::filesystem::path& path, const json& j) {
  fs::write_text_atomic(path, j.dump(1) + "\n");
}

}  // namespace lungplan
