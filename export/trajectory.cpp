#include <cmath>

#include "export/scene.hpp"

namespace lungplan::exporter {

Mesh tube(const std::string& name, const std::vector<planner::Pose>& poses, double r, std::array<float, 3> colour,
          int sides) {
  Mesh m;
  m.name = name;
  m.colour = colour;
  if (poses.size() < 2) return m;
  std::vector<Vec3> dirs;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    // The ring's plane follows the path (its tangent), so rings meet the tube's surface squarely.
    Vec3 d = i + 1 < poses.size() ? Vec3(poses[i + 1].p - poses[i].p) : Vec3(poses[i].p - poses[i - 1].p);
    dirs.push_back(d.norm() > 1e-9 ? Vec3(d.normalized()) : poses[i].t);
  }
  const auto frames = planner::frames_along(dirs);
  for (std::size_t i = 0; i < poses.size(); ++i)
    for (int s = 0; s < sides; ++s) {
      const double a = 2 * M_PI * s / sides;
      m.vertices.push_back(poses[i].p + r * (std::cos(a) * frames[i].col(0) + std::sin(a) * frames[i].col(1)));
    }
  const int n = int(poses.size());
  for (int i = 0; i + 1 < n; ++i)
    for (int s = 0; s < sides; ++s) {
      const int a = i * sides + s, b = i * sides + (s + 1) % sides, c = (i + 1) * sides + s,
                d = (i + 1) * sides + (s + 1) % sides;
      m.triangles.push_back({a, b, d});
      m.triangles.push_back({a, d, c});
    }
  // Caps.
  const int first = int(m.vertices.size());
  m.vertices.push_back(poses.front().p);
  const int last = int(m.vertices.size());
  m.vertices.push_back(poses.back().p);
  for (int s = 0; s < sides; ++s) {
    m.triangles.push_back({first, (s + 1) % sides, s});
    m.triangles.push_back({last, (n - 1) * sides + s, (n - 1) * sides + (s + 1) % sides});
  }
  return m;
}

Mesh sphere(const std::string& name, const Vec3& c, double r, std::array<float, 3> colour) {
  Mesh m;
  m.name = name;
  m.colour = colour;
  const int rings = 12, seg = 24;
  m.vertices.push_back(c + Vec3(0, 0, r));
  for (int i = 1; i < rings; ++i) {
    const double th = M_PI * i / rings;
    for (int j = 0; j < seg; ++j) {
      const double ph = 2 * M_PI * j / seg;
      m.vertices.push_back(c + r * Vec3(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th)));
    }
  }
  m.vertices.push_back(c - Vec3(0, 0, r));
  const int south = int(m.vertices.size()) - 1;
  auto at = [&](int ring, int j) { return 1 + (ring - 1) * seg + (j % seg); };
  for (int j = 0; j < seg; ++j) m.triangles.push_back({0, at(1, j), at(1, j + 1)});
  for (int i = 1; i + 1 < rings; ++i)
    for (int j = 0; j < seg; ++j) {
      m.triangles.push_back({at(i, j), at(i + 1, j), at(i + 1, j + 1)});
      m.triangles.push_back({at(i, j), at(i + 1, j + 1), at(i, j + 1)});
    }
  for (int j = 0; j < seg; ++j) m.triangles.push_back({south, at(rings - 1, j + 1), at(rings - 1, j)});
  return m;
}

Mesh cylinder(const std::string& name, const skeleton::Cylinder& c, std::array<float, 3> colour, float opacity) {
  const double r = std::max(c.radius, 0.2);
  Mesh m = tube(name, {{c.start, c.direction}, {c.end, c.direction}}, r, colour, 24);
  m.opacity = opacity;
  return m;
}

std::vector<Mesh> plan_meshes(const planner::Plan& plan, const RobotSettings& robot, const std::vector<float>& risk) {
  std::vector<Mesh> out;
  const std::string id = plan.id;
  // A needle-only plan (planner/needle.hpp) has neither bronchoscope nor tube.
  if (plan.bronchoscope.size() >= 2)
    out.push_back(
        tube(id + "_bronchoscope", plan.bronchoscope, 0.5 * robot.bronchoscope_diameter_mm, palette::bronchoscope));
  if (plan.tube.size() >= 2) out.push_back(tube(id + "_tube", plan.tube, 0.5 * robot.tube_diameter_mm, palette::tube));
  Mesh needle = tube(id + "_needle", plan.needle, 0.5 * robot.needle_diameter_mm, palette::needle);
  // Shade by the risk along the needle: light green where low, dark green where high.
  const int sides = 16;
  needle.colours.resize(needle.vertices.size(), needle.colour);
  for (std::size_t i = 0; i < plan.needle.size(); ++i) {
    const float w = i < risk.size() ? std::clamp(risk[i], 0.0f, 1.0f) : 0.0f;
    const std::array<float, 3> c = palette::needle_at_risk(w);
    for (int s = 0; s < sides; ++s) needle.colours[i * sides + std::size_t(s)] = c;
  }
  out.push_back(needle);
  out.push_back(sphere(id + "_target", plan.target, 2.5, palette::target));
  return out;
}

namespace {

json display(std::array<float, 3> c) {
  return {{"visibility", true},
          {"opacity", 1.0},
          {"color", {c[0], c[1], c[2]}},
          {"selectedColor", {c[0], c[1], c[2]}},
          {"activeColor", {0.4, 1.0, 0.0}},
          {"propertiesLabelVisibility", false},
          {"pointLabelsVisibility", false},
          {"textScale", 3.0},
          {"glyphType", "Sphere3D"},
          {"glyphScale", 1.0},
          {"glyphSize", 2.0},
          {"useGlyphScale", true},
          {"sliceProjection", false},
          {"lineThickness", 0.5},
          {"lineColorFadingStart", 1.0},
          {"lineColorFadingEnd", 10.0},
          {"lineColorFadingSaturation", 1.0},
          {"lineColorFadingHueOffset", 0.0},
          {"handlesInteractive", false},
          {"snapMode", "toVisibleSurface"}};
}

json control_point(int n, const std::string& label, const Vec3& p) {
  return {{"id", std::to_string(n)},
          {"label", label},
          {"description", ""},
          {"associatedNodeID", ""},
          {"position", {p.x(), p.y(), p.z()}},
          {"orientation", {-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0}},
          {"selected", true},
          {"locked", true},
          {"visibility", true},
          {"positionStatus", "defined"}};
}

json markups_file(json markup) {
  return {{"@schema",
           "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/"
           "markups-schema-v1.0.3.json#"},
          {"markups", json::array({std::move(markup)})}};
}

}  // namespace

json markup_curve(const std::string& name, const std::vector<planner::Pose>& poses, std::array<float, 3> colour,
                  double spacing) {
  json points = json::array();
  double since = 1e9;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    if (i > 0) since += (poses[i].p - poses[i - 1].p).norm();
    if (i == 0 || i + 1 == poses.size() || since >= spacing) {
      points.push_back(
          control_point(int(points.size()) + 1, name + "-" + std::to_string(points.size() + 1), poses[i].p));
      since = 0;
    }
  }
  return markups_file(
      {{"type", "Curve"},
       {"coordinateSystem", "LPS"},
       {"coordinateUnits", "mm"},
       {"locked", true},
       {"fixedNumberOfControlPoints", false},
       {"labelFormat", "%N-%d"},
       {"lastUsedControlPointNumber", points.size()},
       {"controlPoints", points},
       {"measurements",
        json::array({{{"name", "length"}, {"enabled", true}, {"units", "mm"}, {"printFormat", "%-#4.4g%s"}}})},
       {"display", display(colour)}});
}

json markup_point(const std::string& name, const Vec3& p, std::array<float, 3> colour) {
  return markups_file({{"type", "Fiducial"},
                       {"coordinateSystem", "LPS"},
                       {"coordinateUnits", "mm"},
                       {"locked", true},
                       {"labelFormat", "%N-%d"},
                       {"lastUsedControlPointNumber", 1},
                       {"controlPoints", json::array({control_point(1, name, p)})},
                       {"measurements", json::array()},
                       {"display", display(colour)}});
}

}  // namespace lungplan::exporter
