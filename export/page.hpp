#pragma once
// Review pages: qc/review/<id>.html per found plan (one self-contained file: three.js, the
// meshes and a CT crop inlined, nothing fetched) and qc/review/index.html listing every plan.
#include <array>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/json.hpp"
#include "core/volume.hpp"
#include "export/mesh.hpp"

namespace lungplan::exporter {

// Text escaped for HTML and XML attributes and content (&, <, >, ").
std::string markup_escape(const std::string& s);

// three.js as vendored by scripts/setup (npm, third_party/npm): its core, its module and the
// orbit controls. From $LUNGPLAN_THREE_DIR, else the source tree's third_party/npm.
struct ThreeJs {
  std::string core, module, orbit_controls, version;
};
// nullopt with `why` set when three.js is not there.
std::optional<ThreeJs> find_three(std::string& why);

// A crop of the CT (or of the masks where there is no CT) around the target on an axis-aligned
// LPS grid, as bytes (window -1000..400 HU), for the page's slices.
struct PageSlices {
  Vec3 origin = Vec3::Zero(), spacing = Vec3::Ones();  // LPS mm of voxel (0, 0, 0); voxel size
  std::array<int, 3> size{0, 0, 0}, target_index{0, 0, 0};
  std::vector<std::uint8_t> data;  // x fastest
  std::string source;              // what the grey levels are
};
PageSlices ct_crop(const CtVolume& ct, const Vec3& target, double half_width_mm = 55.0, double spacing_mm = 1.0);
PageSlices mask_crop(const Mask& lungs, const Mask& airways, const Mask& vessels, const Vec3& target,
                     double half_width_mm = 55.0, double spacing_mm = 1.0);

struct PageObject {
  std::string name, label, kind;  // kind: "anatomy" or "plan"
  const Mesh* mesh = nullptr;
};

// The CT's HU along the needle's axis, from its start to the target (planner/ct_check.hpp), with
// the soft-tissue threshold the plan was checked against.
struct HuProfile {
  double step_mm = 0.5, threshold_hu = 0, parenchyma_hu = 0;
  std::vector<double> hu;
};
// The profile as an inline SVG chart (no script): the HU line, the threshold dashed, the
// parenchyma dotted, the target at the right end.
std::string hu_profile_svg(const HuProfile& p);

struct ReviewPage {
  std::string id, title;
  std::optional<HuProfile> hu;                               // when the plan was checked in a CT
  std::vector<std::pair<std::string, std::string>> numbers;  // the plan's measures, as shown
  std::vector<PageObject> objects;
  std::optional<PageSlices> slices;
  Vec3 camera_target = Vec3::Zero(), camera_direction = Vec3::UnitY();
  double camera_distance = 150;
  json legend = json::array();  // [name, colour] or [name, [low colour, high colour]]
  std::string notice;           // shown above the numbers when not empty (anatomy corrected by hand)
};
std::string review_page_html(const ReviewPage& page, const ThreeJs& three);

// The index: every plan, found or not, with its measures or its reason, linking the pages; one
// column per number (index_numbers), the margin's next to the status, and the table scrolls
// inside its box in a window narrower than it.
struct IndexRow {
  std::string id, status, region, reason;
  std::vector<std::pair<std::string, std::string>> numbers;  // column name (with unit), value
  bool page = false;
};
std::string review_index_html(const std::string& workspace_name, const std::vector<IndexRow>& rows,
                              const std::string& notice = "");

// A copy with at most max_triangles (decimated), for the pages.
Mesh lighter(const Mesh& m, std::size_t max_triangles);

// A screenshot of a review page by headless Chromium (software WebGL) when it is on PATH
// ($LUNGPLAN_CHROMIUM names another), driven over its DevTools pipe (export/browser.cpp). The
// browser is started first, open() loads the page, finish() waits until the page says it is
// ready (window.lungplanReady), writes the PNG and closes the browser. Most of the 4-6 s this
// takes is the browser starting and SwiftShader drawing, so the export does its other work in
// between. A shot not finished (an exception in between) has its browser stopped and leaves no
// file.
class PageShot {
 public:
  PageShot();
  ~PageShot();
  PageShot(const PageShot&) = delete;
  PageShot& operator=(const PageShot&) = delete;
  void open(const std::filesystem::path& html, const std::filesystem::path& png);
  // True when the PNG was written; false with `why` otherwise (no browser, or it failed).
  bool finish(std::string& why);

 private:
  class Pipe;
  void stop();
  std::unique_ptr<Pipe> pipe_;
  std::filesystem::path profile_, png_;
  std::string session_, why_;
  int pid_ = -1;
};

}  // namespace lungplan::exporter
