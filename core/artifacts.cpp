#include "core/artifacts.hpp"

#include <algorithm>

namespace lungplan {

std::vector<std::filesystem::path> Workspace::plan_files() const {
  std::vector<std::filesystem::path> out;
  const auto dir = folder(artifacts::plans_dir);
  if (!std::filesystem::is_directory(dir)) return out;
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (e.path().extension() == artifacts::plan_extension && e.path().filename() != "manifest.json")
      out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace lungplan
