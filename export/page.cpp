#include "export/page.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "export/surface.hpp"

namespace lungplan::exporter {

namespace assets {
extern const char* const viewer_js;
extern const char* const page_css;
}  // namespace assets

namespace stdfs = std::filesystem;

namespace {

std::string base64(std::string_view in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const auto n = std::uint32_t(std::uint8_t(in[i])) << 16 | std::uint32_t(std::uint8_t(in[i + 1])) << 8 |
                   std::uint32_t(std::uint8_t(in[i + 2]));
    for (int s : {18, 12, 6, 0}) out.push_back(k[(n >> s) & 63]);
  }
  if (i < in.size()) {
    std::uint32_t n = std::uint32_t(std::uint8_t(in[i])) << 16;
    if (i + 1 < in.size()) n |= std::uint32_t(std::uint8_t(in[i + 1])) << 8;
    out.push_back(k[(n >> 18) & 63]);
    out.push_back(k[(n >> 12) & 63]);
    out.push_back(i + 1 < in.size() ? k[(n >> 6) & 63] : '=');
    out.push_back('=');
  }
  return out;
}

template <class T>
std::string base64_of(const std::vector<T>& v) {
  return base64(std::string_view(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T)));
}

std::string data_url(const std::string& js) { return "data:text/javascript;base64," + base64(js); }

// Text inside <script> must not close it early.
std::string script_safe(std::string s) {
  for (std::size_t at = 0; (at = s.find("</", at)) != std::string::npos; at += 3) s.replace(at, 2, "<\\/");
  return s;
}

json object_json(const PageObject& o) {
  const Mesh& m = *o.mesh;
  std::vector<float> pos;
  std::vector<std::uint32_t> idx;
  pos.reserve(3 * m.vertices.size());
  for (const auto& v : m.vertices)
    for (int k = 0; k < 3; ++k) pos.push_back(float(v[k]));
  for (const auto& t : m.triangles)
    for (int v : t) idx.push_back(std::uint32_t(v));
  json j = {{"name", o.name},
            {"label", o.label},
            {"kind", o.kind},
            {"colour", m.colour},
            {"opacity", m.opacity},
            {"positions", base64_of(pos)},
            {"indices", base64_of(idx)},
            {"colours", nullptr}};
  if (m.has_vertex_colours()) {
    std::vector<float> col;
    for (const auto& c : m.colours) col.insert(col.end(), c.begin(), c.end());
    j["colours"] = base64_of(col);
  }
  return j;
}

// The crop's grid around the target, and the callback that fills each voxel from a world point.
template <class Sample>
PageSlices crop(const Vec3& target, double half, double spacing, Sample&& sample) {
  PageSlices s;
  const int n = int(std::ceil(2 * half / spacing)) + 1;
  s.size = {n, n, n};
  s.spacing = Vec3::Constant(spacing);
  s.origin = target - Vec3::Constant(half);
  s.target_index = {n / 2, n / 2, n / 2};
  s.data.resize(std::size_t(n) * std::size_t(n) * std::size_t(n));
  std::size_t at = 0;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) s.data[at++] = sample(s.origin + spacing * Vec3(i, j, k));
  return s;
}

}  // namespace

std::string markup_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

std::optional<ThreeJs> find_three(std::string& why) {
  const char* env = std::getenv("LUNGPLAN_THREE_DIR");
  const stdfs::path dir = env && *env ? stdfs::path(env) : stdfs::path(LUNGPLAN_THREE_DIR);
  const stdfs::path core = dir / "build/three.core.js", module = dir / "build/three.module.js",
                    orbit = dir / "examples/jsm/controls/OrbitControls.js";
  for (const auto& p : {core, module, orbit})
    if (!stdfs::exists(p)) {
      why = "three.js is not vendored ('" + p.string() + "' is missing): run scripts/setup, or set LUNGPLAN_THREE_DIR";
      return std::nullopt;
    }
  ThreeJs t{fs::read_text(core), fs::read_text(module), fs::read_text(orbit), ""};
  // The module imports its core by a relative path, which a data: URL cannot resolve: by name.
  for (std::string q : {"'./three.core.js'", "\"./three.core.js\""})
    for (std::size_t at = 0; (at = t.module.find(q, at)) != std::string::npos;)
      t.module.replace(at, q.size(), "'three/core'");
  if (stdfs::exists(dir / "package.json")) t.version = read_json_file(dir / "package.json").value("version", "");
  return t;
}

PageSlices ct_crop(const CtVolume& ct, const Vec3& target, double half, double spacing) {
  PageSlices s = crop(target, half, spacing, [&](const Vec3& p) {
    const double hu = ct.at_world(p, -1000);
    return std::uint8_t(std::clamp((hu + 1000.0) / 1400.0 * 255.0, 0.0, 255.0));
  });
  s.source = "CT, window -1000 to 400 HU";
  return s;
}

PageSlices mask_crop(const Mask& lungs, const Mask& airways, const Mask& vessels, const Vec3& target, double half,
                     double spacing) {
  PageSlices s = crop(target, half, spacing, [&](const Vec3& p) -> std::uint8_t {
    if (vessels.at_world(p, 0)) return 230;
    if (airways.at_world(p, 0)) return 20;
    if (lungs.at_world(p, 0)) return 70;
    return 150;
  });
  s.source = "masks (no CT): lung dark, airways black, vessels white";
  return s;
}

Mesh lighter(const Mesh& m, std::size_t max_triangles) {
  Mesh out = m;
  if (out.triangles.size() > max_triangles) decimate_fast(out, double(max_triangles) / double(out.triangles.size()));
  return out;
}

std::string hu_profile_svg(const HuProfile& p) {
  constexpr double w = 300, h = 120, left = 34, right = 6, top = 6, bottom = 18;
  double lo = std::min(p.parenchyma_hu, p.threshold_hu), hi = std::max(p.threshold_hu, 100.0);
  for (double v : p.hu) lo = std::min(lo, v), hi = std::max(hi, v);
  lo -= 50, hi += 50;
  const double length = p.step_mm * double(std::max<std::size_t>(1, p.hu.size()) - 1);
  const auto x = [&](std::size_t i) {
    return left + (w - left - right) * (p.hu.size() > 1 ? double(i) / double(p.hu.size() - 1) : 0);
  };
  const auto y = [&](double v) { return top + (h - top - bottom) * (hi - v) / (hi - lo); };
  const auto num = [](double v) { return std::to_string(int(std::lround(v))); };
  std::string points;
  for (std::size_t i = 0; i < p.hu.size(); ++i) points += num(x(i) * 10) + "," + num(y(p.hu[i]) * 10) + " ";
  std::string s =
      "<svg id=\"hu-profile\" viewBox=\"0 0 " + num(w) + " " + num(h) +
      "\" width=\"100%\" role=\"img\" aria-label=\"HU along the needle\">\n"
      "<g transform=\"scale(0.1)\"><polyline fill=\"none\" stroke=\"#ff4fa3\" stroke-width=\"15\" points=\"" +
      points + "\"/></g>\n";
  const auto hline = [&](double v, const char* dash, const char* label) {
    return "<line x1=\"" + num(left) + "\" x2=\"" + num(w - right) + "\" y1=\"" + num(y(v)) + "\" y2=\"" + num(y(v)) +
           "\" stroke=\"#aaa\" stroke-dasharray=\"" + dash + "\"/><text x=\"2\" y=\"" + num(y(v) + 3) +
           "\" font-size=\"8\" fill=\"#ccc\">" + label + " " + num(v) + "</text>\n";
  };
  s += hline(p.threshold_hu, "4 2", "tissue");
  s += hline(p.parenchyma_hu, "1 2", "lung");
  s += "<text x=\"" + num(left) + "\" y=\"" + num(h - 4) + "\" font-size=\"8\" fill=\"#ccc\">start</text><text x=\"" +
       num(w - right - 60) + "\" y=\"" + num(h - 4) + "\" font-size=\"8\" fill=\"#ccc\">target, " + num(length) +
       " mm</text>\n</svg>\n";
  return s;
}

std::string review_page_html(const ReviewPage& p, const ThreeJs& three) {
  json data = {{"title", p.title},
               {"numbers", p.numbers},
               {"legend", p.legend},
               {"objects", json::array()},
               {"slices", nullptr},
               {"camera",
                {{"target", {p.camera_target.x(), p.camera_target.y(), p.camera_target.z()}},
                 {"direction", {p.camera_direction.x(), p.camera_direction.y(), p.camera_direction.z()}},
                 {"distance", p.camera_distance}}}};
  for (const auto& o : p.objects) data["objects"].push_back(object_json(o));
  if (p.slices) {
    const auto& s = *p.slices;
    data["slices"] = {{"origin", {s.origin.x(), s.origin.y(), s.origin.z()}},
                      {"spacing", {s.spacing.x(), s.spacing.y(), s.spacing.z()}},
                      {"size", s.size},
                      {"target_index", s.target_index},
                      {"data", base64_of(s.data)},
                      {"source", s.source}};
  }
  const json imports = {{"imports",
                         {{"three", data_url(three.module)},
                          {"three/core", data_url(three.core)},
                          {"three/addons/controls/OrbitControls.js", data_url(three.orbit_controls)}}}};
  std::string h = "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n";
  h += "<meta name=\"generator\" content=\"lungplan, three.js " + markup_escape(three.version) + "\">\n";
  h += "<title>lungplan review: " + markup_escape(p.id) + "</title>\n<style>\n" + std::string(assets::page_css) +
       "</style>\n";
  h += "<script type=\"importmap\">" + imports.dump() + "</script>\n</head>\n<body>\n<div id=\"view\"></div>\n";
  h += "<aside>\n<h1 id=\"title\"></h1>\n";
  if (!p.notice.empty()) h += "<p class=\"notice\" id=\"hand-edits\">" + markup_escape(p.notice) + "</p>\n";
  h += "<table id=\"numbers\"></table>\n";
  if (p.hu)
    h += "<h2>The CT along the needle</h2>\n" + hu_profile_svg(*p.hu) +
         "<p class=\"note\">HU on the needle's axis from its start (left) to the target (right); dashed: the "
         "scan's soft-tissue threshold, which no point of the needle or the ring round it may pass before the "
         "target's own tissue.</p>\n";
  h += "<h2>Legend</h2>\n<div id=\"legend\"></div>\n"
       "<h2>Objects</h2>\n<div id=\"objects\"></div>\n<h2>Slices through the target</h2>\n"
       "<div class=\"note\" id=\"slices-source\"></div>\n<div id=\"slices\"></div>\n"
       "<p class=\"note\">Drag to turn, scroll to zoom, right-drag to pan. The plan is drawn over the anatomy. "
       "Coordinates are LPS millimetres (RAS: x and y negated). <a href=\"index.html\">All plans</a></p>\n</aside>\n";
  h += "<script type=\"application/json\" id=\"lungplan-data\">" + script_safe(data.dump()) + "</script>\n";
  h += "<script type=\"module\">\n" + script_safe(assets::viewer_js) + "</script>\n</body>\n</html>\n";
  return h;
}

// Long because it is the page's markup, its style, header row and rows in turn.
std::string review_index_html(const std::string& workspace_name, const std::vector<IndexRow>& rows,
                              const std::string& notice) {
  // One column per number, in the order the rows give them; the margin's next to the status.
  std::vector<std::string> columns;
  for (const auto& r : rows)
    for (const auto& [k, v] : r.numbers)
      if (std::find(columns.begin(), columns.end(), k) == columns.end()) columns.push_back(k);
  std::stable_partition(columns.begin(), columns.end(), [](const std::string& c) { return c.rfind("margin", 0) == 0; });
  const auto margin_end =
      std::find_if(columns.begin(), columns.end(), [](const std::string& c) { return c.rfind("margin", 0) != 0; });
  const auto cell = [](const IndexRow& r, const std::string& c) {
    const auto it = std::find_if(r.numbers.begin(), r.numbers.end(), [&](const auto& kv) { return kv.first == c; });
    return "<td class=\"num\">" + (it == r.numbers.end() ? std::string() : markup_escape(it->second)) + "</td>";
  };
  std::string h = "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>lungplan plans: " +
                  markup_escape(workspace_name) + "</title>\n<style>\n" + std::string(assets::page_css) +
                  "body { display: block; padding: 12px 18px; overflow: auto; }\n"
                  // The table scrolls inside its box when the window is narrower than it.
                  ".table-box { max-width: 100%; overflow-x: auto; }\n"
                  "table { border-collapse: collapse; }\n"
                  "td, th { border-bottom: 1px solid #333; padding: 3px 8px; text-align: left; vertical-align: top; }\n"
                  "th { white-space: normal; min-width: 4em; }\n"
                  "td.num { white-space: nowrap; text-align: right; }\n"
                  "td.why { min-width: 16em; max-width: 40em; }\n</style>\n</head>\n"
                  "<body>\n<h1>lungplan plans: " +
                  markup_escape(workspace_name) + "</h1>\n" +
                  (notice.empty() ? "" : "<p class=\"notice\" id=\"hand-edits\">" + markup_escape(notice) + "</p>\n") +
                  "<div class=\"table-box\">\n<table id=\"plans\">\n<tr><th>plan</th><th>status</th>";
  for (auto c = columns.begin(); c != margin_end; ++c) h += "<th>" + markup_escape(*c) + "</th>";
  h += "<th>region</th>";
  for (auto c = margin_end; c != columns.end(); ++c) h += "<th>" + markup_escape(*c) + "</th>";
  h += "<th>why not found</th></tr>\n";
  for (const auto& r : rows) {
    h += "<tr><td>" +
         (r.page ? "<a href=\"" + markup_escape(r.id) + ".html\">" + markup_escape(r.id) + "</a>"
                 : markup_escape(r.id)) +
         "</td><td>" + markup_escape(r.status) + "</td>";
    for (auto c = columns.begin(); c != margin_end; ++c) h += cell(r, *c);
    h += "<td>" + markup_escape(r.region) + "</td>";
    for (auto c = margin_end; c != columns.end(); ++c) h += cell(r, *c);
    h += "<td class=\"why\">" + markup_escape(r.reason) + "</td></tr>\n";
  }
  h += "</table>\n</div>\n";
  if (rows.empty())
    h += "<p id=\"no-plans\">No plans: this workspace was run without targets (no targets.file, targets.points or "
         "nodules), so only the anatomy was exported: the meshes and the Slicer scene in meshes/, and for a DICOM CT "
         "the masks as a DICOM SEG.</p>\n";
  h += "<p class=\"note\">Each linked page opens offline: three.js, the meshes and the slices are in the file.</p>\n"
       "</body>\n</html>\n";
  return h;
}

}  // namespace lungplan::exporter
