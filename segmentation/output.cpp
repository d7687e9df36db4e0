#include <fstream>
#include <iomanip>
#include <sstream>

#include "core/fs.hpp"
#include "core/io.hpp"
#include "segmentation/segment.hpp"

namespace lungplan::segmentation {

std::vector<std::string> write_result(const Result& r, const std::filesystem::path& dir) {
  fs::ensure_dir(dir);
  std::vector<std::string> files = {"lungs.nii.gz", "airways.nii.gz", "vessels.nii.gz", "risk.nii.gz", "obstacles.nii.gz"};
  io::write(dir / "lungs.nii.gz", r.lungs);
  io::write(dir / "airways.nii.gz", r.airways);
  io::write(dir / "vessels.nii.gz", r.vessels);
  io::write(dir / "risk.nii.gz", r.risk);
  io::write(dir / "obstacles.nii.gz", obstacle_volume(r));
  if (!r.nodules.empty()) {
    io::write(dir / "nodules.nii.gz", r.nodules);
    files.push_back("nodules.nii.gz");
  }
  if (!r.fissures.empty()) {
    io::write(dir / "fissures.nii.gz", r.fissures);
    files.push_back("fissures.nii.gz");
  }
  json lungs = json::object();
  for (std::size_t i = 0; i < r.lung_labels.size(); ++i) lungs[std::to_string(i + 1)] = r.lung_labels[i];
  const json labels = {{"format", "lungplan.segmentation-labels/1"},
                       {"lungs", lungs},
                       {"planning_regions", r.planning_regions},
                       {"obstacles", {{"0", "free lung"}, {"1", "airway"}, {"2", "large vessel"}, {"3", "fissure"},
                                      {"4", "outside the lungs"}}},
                       {"airways", "0/1 lumen"},
                       {"vessels", "0/1 large vessels"},
                       {"risk", "float32 small-vessel risk in [0, 1]"}};
  write_json_atomic(dir / "labels.json", labels);
  files.push_back("labels.json");
  if (!r.targets.empty()) {
    std::ostringstream csv;
    csv << "id,x,y,z\n" << std::setprecision(10);
    for (const auto& [id, p] : r.targets) csv << id << "," << p.x() << "," << p.y() << "," << p.z() << "\n";
    fs::write_text_atomic(dir / "targets.csv", csv.str());
    files.push_back("targets.csv");
  }
  return files;
}

}  // namespace lungplan::segmentation
