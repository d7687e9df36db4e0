#include <algorithm>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "core/artifacts.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "segmentation/segment.hpp"

namespace lungplan::segmentation {

std::vector<std::string> write_result(const Result& r, const std::filesystem::path& dir, const Provenance& origin) {
  namespace a = artifacts;
  fs::ensure_dir(dir);
  std::vector<std::string> files;
  const auto put = [&](const Artifact& art) {
    files.emplace_back(art.name);
    return dir / art.name;
  };
  io::write(put(a::lungs), r.lungs, origin);
  io::write(put(a::airways), r.airways, origin);
  io::write(put(a::vessels), r.vessels, origin);
  io::write(put(a::risk), r.risk, origin);
  io::write(put(a::obstacles), obstacle_volume(r), origin);
  if (!r.nodules.empty()) io::write(put(a::nodules), r.nodules, origin);
  if (!r.fissures.empty()) io::write(put(a::fissures), r.fissures, origin);
  json lungs = json::object();
  for (std::size_t i = 0; i < r.lung_labels.size(); ++i) lungs[std::to_string(i + 1)] = r.lung_labels[i];
  const json labels = {{"format", "lungplan.segmentation-labels/1"},
                       {"lungs", lungs},
                       {"planning_regions", r.planning_regions},
                       {"obstacles",
                        {{"0", "free lung"},
                         {"1", "airway"},
                         {"2", "large vessel"},
                         {"3", "fissure"},
                         {"4", "outside the lungs"},
                         {"5", "soft tissue the CT shows and no mask holds"}}},
                       {"airways", "0/1 lumen"},
                       {"vessels", "0/1 large vessels"},
                       {"risk", "float32 small-vessel risk in [0, 1]"}};
  write_json_atomic(put(a::label_names), stamped(labels, origin));
  if (!r.targets.empty()) {
    std::ostringstream csv;
    csv << "id,x,y,z\n" << std::setprecision(10);
    for (const auto& [id, p] : r.targets) csv << id << "," << p.x() << "," << p.y() << "," << p.z() << "\n";
    fs::write_text_atomic(put(a::segmentation_targets), csv.str());
  }
  return files;
}

std::vector<std::string> rebuild_from_edits(const Workspace& ws, const std::vector<std::string>& edited,
                                            const Provenance& origin) {
  namespace a = artifacts;
  const auto was_edited = [&](const Artifact& art) {
    return std::find(edited.begin(), edited.end(), art.rel()) != edited.end();
  };
  if (was_edited(a::obstacles)) return {};
  if (!was_edited(a::lungs) && !was_edited(a::airways) && !was_edited(a::vessels) && !was_edited(a::fissures))
    return {};
  Result r;
  r.lungs = io::read_mask(ws(a::lungs));
  r.airways = io::read_mask_on_grid(ws(a::airways), r.lungs.grid);
  r.vessels = io::read_mask_on_grid(ws(a::vessels), r.lungs.grid);
  if (std::filesystem::exists(ws(a::fissures))) r.fissures = io::read_mask_on_grid(ws(a::fissures), r.lungs.grid);
  // The soft tissue the CT shows and no mask held stays an obstacle where the edited masks do not
  // now say what it is.
  {
    const Mask before = io::read_mask_on_grid(ws(a::obstacles), r.lungs.grid);
    r.unmasked = Mask(r.lungs.grid, 0);
    r.fissure_sheets = Mask(r.lungs.grid, 0);
    for (std::size_t n = 0; n < before.data.size(); ++n) {
      r.unmasked.data[n] = before.data[n] == obstacle::unmasked_tissue;
      // The sheets found in the CT among them, unless the fissures themselves were edited.
      r.fissure_sheets.data[n] = !was_edited(a::fissures) && before.data[n] == obstacle::fissure;
    }
  }
  io::write(ws(a::obstacles), obstacle_volume(r), origin);
  return {a::obstacles.rel()};
}

}  // namespace lungplan::segmentation
