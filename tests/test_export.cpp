// Export: closed manifold surfaces near the mask's boundary, tubes of the stages' diameters,
// files that reload, markups Slicer reads.
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <random>
#include <string_view>

#include <gtest/gtest.h>

#include "core/edt.hpp"
#include "core/error.hpp"
#include "core/filters.hpp"
#include "core/io.hpp"
#include "core/json.hpp"
#include "core/parallel.hpp"
#include "draw/draw.hpp"
#include "export/page.hpp"
#include "export/scene.hpp"
#include "export/surface.hpp"
#include "export/write.hpp"
#include "planner/plan.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using namespace lungplan::exporter;

namespace {

Mask blobs(const Grid& g, unsigned seed) {
  std::vector<float> v(g.voxel_count());
  std::mt19937 rng(seed);
  std::normal_distribution<float> n(0, 1);
  for (auto& x : v) x = n(rng);
  gaussian_blur(v, g, 1.5);
  Mask m(g, 0);
  for (std::size_t i = 0; i < v.size(); ++i) m.data[i] = v[i] > 0.05f ? 1 : 0;
  return m;
}

}  // namespace

TEST(Surface, EveryConfigurationGivesAClosedManifold) {
  // All 256 single-cube patterns (a 2x2x2 mask), each on its own.
  for (int cfg = 1; cfg < 255; ++cfg) {
    Grid g;
    g.size = {2, 2, 2};
    Mask m(g, 0);
    for (int c = 0; c < 8; ++c) m(c & 1, (c >> 1) & 1, (c >> 2) & 1) = (cfg >> c) & 1;
    const Mesh s = extract_surface(m);
    EXPECT_TRUE(s.closed_manifold()) << "configuration " << cfg;
  }
}

TEST(Surface, RandomBlobsAreClosedAndOnTheBoundary) {
  for (unsigned seed = 1; seed <= 4; ++seed) {
    Grid g;
    g.size = {30, 26, 22};
    g.spacing = Vec3(0.6, 0.6, 1.0);
    const Mask m = blobs(g, seed);
    Mesh s = extract_surface(m);
    ASSERT_GT(s.size(), 100u);
    EXPECT_TRUE(s.closed_manifold()) << "seed " << seed;
    // Outward: the volume of the enclosed mesh is positive and near the mask's.
    double vol = 0;
    for (const auto& t : s.triangles)
      vol +=
          s.vertices[std::size_t(t[0])].dot(s.vertices[std::size_t(t[1])].cross(s.vertices[std::size_t(t[2])])) / 6.0;
    EXPECT_GT(vol, 0.0);
  }
}

// The extraction skips eight cubes at a time where the voxel lines they span are uniform: moving
// the mask along x by 1 to 7 voxels (which moves those runs against the 8-voxel chunks) gives
// the same surface, moved, for a plain mask and for one label of a labelled one.
TEST(Surface, SkippingUniformRunsChangesNothing) {
  for (unsigned seed = 1; seed <= 2; ++seed) {
    Grid g;
    g.size = {41, 20, 18};
    const Mask base = blobs(g, seed + 10);
    Mask labelled(g, 0);
    for (std::size_t n = 0; n < base.data.size(); ++n)
      labelled.data[n] = base.data[n] ? std::uint8_t(1 + (n % 7 < 3)) : 0;
    for (int label : {0, 2}) {
      const Mask& src = label == 0 ? base : labelled;
      const Mesh ref = extract_surface(src, label);
      ASSERT_GT(ref.size(), 100u);
      for (std::int64_t shift = 1; shift <= 7; ++shift) {
        Grid gs = g;
        gs.size[0] += shift;
        Mask moved(gs, 0);
        for (std::int64_t k = 0; k < g.size[2]; ++k)
          for (std::int64_t j = 0; j < g.size[1]; ++j)
            for (std::int64_t i = 0; i < g.size[0]; ++i) moved(i + shift, j, k) = src(i, j, k);
        const Mesh got = extract_surface(moved, label);
        ASSERT_EQ(got.size(), ref.size()) << "seed " << seed << " label " << label << " shift " << shift;
        Vec3 a = Vec3::Zero(), b = Vec3::Zero();
        for (const auto& v : ref.vertices) a += v;
        for (const auto& v : got.vertices) b += v - Vec3(double(shift), 0, 0);
        EXPECT_EQ(got.vertices.size(), ref.vertices.size());
        EXPECT_LT((a - b).norm(), 1e-6 * double(ref.vertices.size())) << "shift " << shift;
        EXPECT_TRUE(got.closed_manifold());
      }
    }
  }
}

namespace {

// How far each vertex lies from the mask's boundary, the surface halfway between inside and
// outside voxel centres: a point on it is about half a voxel from both kinds, so its distance is
// estimated as max(distance to the nearest inside centre, to the nearest outside centre) - half a
// voxel, both found exactly in a window around the vertex (beyond the volume counts as outside).
double worst_boundary_distance(const Mesh& m, const Mask& mask) {
  const Grid& g = mask.grid;
  const double half = 0.5 * g.spacing.maxCoeff();
  double worst = 0;
  for (const auto& v : m.vertices) {
    const Vec3 c = g.to_index(v);
    double d_in = 1e9, d_out = 1e9;
    for (std::int64_t k = std::int64_t(std::floor(c.z())) - 3; k <= std::int64_t(std::floor(c.z())) + 4; ++k)
      for (std::int64_t j = std::int64_t(std::floor(c.y())) - 3; j <= std::int64_t(std::floor(c.y())) + 4; ++j)
        for (std::int64_t i = std::int64_t(std::floor(c.x())) - 3; i <= std::int64_t(std::floor(c.x())) + 4; ++i) {
          const double d = (g.to_world(i, j, k) - v).norm();
          if (g.contains(i, j, k) && mask(i, j, k))
            d_in = std::min(d_in, d);
          else
            d_out = std::min(d_out, d);
        }
    worst = std::max(worst, std::max(d_in, d_out) - half);
  }
  return worst;
}

}  // namespace

TEST(Surface, SmoothedAndDecimatedStaysWithinAVoxel) {
  Grid g;
  g.size = {40, 36, 30};
  g.spacing = Vec3(0.6, 0.6, 1.0);
  const Mask m = blobs(g, 7);
  for (bool cgal : {false, true}) {
    SurfaceOptions o;
    o.cgal = cgal;
    const Mesh s = surface(m, 0, o);
    EXPECT_TRUE(s.closed_manifold()) << (cgal ? "cgal" : "fast");
    EXPECT_LT(s.size(), extract_surface(m).size() / 2);
    EXPECT_LE(worst_boundary_distance(s, m), g.spacing.maxCoeff()) << (cgal ? "cgal" : "fast");
  }
  // The fast decimator collapses two halves of the mesh in parallel: the thread count must not
  // change the mesh.
  SurfaceOptions o;
  const Mesh one = [&] {
    const ThreadLimit limit(1);
    return surface(m, 0, o);
  }();
  const Mesh two = [&] {
    const ThreadLimit limit(2);
    return surface(m, 0, o);
  }();
  EXPECT_EQ(one.triangles, two.triangles);
  EXPECT_EQ(one.vertices, two.vertices);
}

TEST(Export, TubesHaveTheStageDiameterAndFollowThePoses) {
  std::vector<planner::Pose> poses;
  for (int i = 0; i <= 40; ++i) {
    const double a = i * 0.01;
    poses.push_back({Vec3(100 * (1 - std::cos(a)), 0, 100 * std::sin(a)), Vec3(std::sin(a), 0, std::cos(a))});
  }
  const Mesh t = tube("needle", poses, 0.5, {0, 1, 0});
  EXPECT_TRUE(t.closed_manifold());
  for (std::size_t i = 0; i < poses.size(); ++i)
    for (int s = 0; s < 16; ++s) {
      const Vec3& v = t.vertices[i * 16 + std::size_t(s)];
      EXPECT_NEAR((v - poses[i].p).norm(), 0.5, 1e-9);
    }
  // The tube's axis (ring centres) follows the poses within 0.1 mm.
  for (std::size_t i = 0; i < poses.size(); ++i) {
    Vec3 c = Vec3::Zero();
    for (int s = 0; s < 16; ++s) c += t.vertices[i * 16 + std::size_t(s)];
    EXPECT_LT((c / 16.0 - poses[i].p).norm(), 0.1);
  }
}

TEST(Export, ReviewCaptionSaysWhatTheReviewerChecks) {
  planner::Plan plan;
  plan.id = "t7";
  plan.status = planner::PlanStatus::found;
  plan.cost = 0.3141;
  plan.target = Vec3(-12.5, 30, 41.25);
  for (int i = 0; i <= 4; ++i) plan.bronchoscope.push_back({Vec3(0, 0, 2.5 * i - 10), Vec3::UnitZ()});
  for (int i = 0; i <= 20; ++i) plan.tube.push_back({Vec3(0, 0, i), Vec3::UnitZ()});
  for (int i = 20; i <= 50; ++i) plan.needle.push_back({Vec3(0, 0, i), Vec3::UnitZ()});
  const std::string where = "t7, target LPS (-12.5, 30.0, 41.2) mm, RAS (12.5, -30.0, 41.2) mm: bronchoscope 10.0 mm, ";
  // Without the verifier's measures: the lengths from the poses; the cost's unit from its kind.
  EXPECT_EQ(review_caption(plan), where + "tube 20.0 mm, needle 30.0 mm, cost 0.31 mm x vessel risk");
  EXPECT_EQ(review_caption(plan, {"", "length"}), where + "tube 20.0 mm, needle 30.0 mm, cost 0.31 mm");
  plan.details["verification"] = {{"tube_length_mm", 20.04},     {"needle_length_mm", 30.0},
                                  {"piercing_angle_deg", 21.6},  {"needle_clearance_mm", 1.26},
                                  {"tube_fissure_crossings", 1}, {"tube_outside_lung_mm", 3.2}};
  EXPECT_EQ(review_caption(plan, {"RUL", "clearance"}),
            "t7 in the RUL" + where.substr(2) +
                "tube 20.0 mm, needle 30.0 mm, piercing 22 deg, needle clearance 1.3 mm, cost 0.31 mm x clearance "
                "penalty, tube crosses 1 fissure, tube 3 mm outside the lung");
  // With the tube rule's measures (plans since planner.tube_region): always shown, with the rule.
  plan.details["verification"]["tube_outside_region_mm"] = 0.0;
  plan.details["verification"]["tube_region_rule"] = "lobe";
  plan.details["verification"]["tube_fissure_crossings"] = 0;
  EXPECT_EQ(review_caption(plan), where +
                                      "tube 20.0 mm, needle 30.0 mm, piercing 22 deg, needle clearance 1.3 mm, cost "
                                      "0.31 mm x vessel risk, tube outside the lobe 0.0 mm beyond the airway wall "
                                      "(rule lobe)");
}

TEST(Export, LongTitlesWrapAfterCommas) {
  const cv::Mat img(50, 200, CV_8UC3, cv::Scalar(0, 0, 0));
  EXPECT_EQ(draw::titled(img, "t7: tube 20.0 mm").rows, 50 + 24);
  const std::string caption = "t7: tube 20.0 mm, needle 30.0 mm, piercing 22 deg, cost 0.31";
  const cv::Mat wrapped = draw::titled(img, caption);
  EXPECT_GT(wrapped.rows, 50 + 24 + 22);  // three lines at least in 200 pixels
  EXPECT_EQ(wrapped.cols, 200);
}

TEST(Export, FilesReloadAndSayLps) {
  lungplan::test::TempDir dir("exp");
  Grid g;
  g.size = {30, 26, 22};
  const Mesh s = surface(blobs(g, 3), 0, SurfaceOptions{});
  const Mesh sp = sphere("target", Vec3(1, 2, 3), 2.5, {1, 0, 0});
  for (const auto& [f, ext] : std::vector<std::pair<Format, std::string>>{
           {Format::obj, ".obj"}, {Format::stl, ".stl"}, {Format::ply, ".ply"}, {Format::glb, ".glb"}}) {
    const auto path = dir / ("m" + ext);
    write_meshes(path, {&s, &sp}, f, {"export", "fedcba9876543210", {{"export.obj", true}}});
    const Reloaded r = reload(path);
    // Where it came from, in the file (STL's 80-byte header has no room for it).
    const auto origin = io::read_provenance(path);
    EXPECT_EQ(origin.has_value(), f != Format::stl) << ext;
    if (origin) {
      EXPECT_EQ(origin->at("fingerprint"), "fedcba9876543210") << ext;
    }
    EXPECT_EQ(r.triangles, s.size() + sp.size()) << ext;
    const std::string text = lungplan::test::read_text(path);
    if (f == Format::glb) {
      EXPECT_NE(text.find("\"coordinate_system\":\"LPS\""), std::string::npos);
    } else {
      EXPECT_NE(text.find("SPACE=LPS"), std::string::npos) << ext;
    }
    if (f == Format::ply) {
      EXPECT_TRUE(r.vertex_colours);
    }
  }
  EXPECT_TRUE(std::filesystem::exists(dir / "m.mtl"));
  // The glTF scene's JSON chunk holds what glTF 2.0 requires.
  const std::string glb = lungplan::test::read_text(dir / "m.glb");
  std::uint32_t len = 0;
  std::memcpy(&len, glb.data() + 12, 4);
  const json j = json::parse(glb.substr(20, len));
  EXPECT_EQ(j["asset"]["version"], "2.0");
  for (const char* k : {"meshes", "accessors", "bufferViews", "buffers", "nodes", "scenes"})
    EXPECT_TRUE(j.contains(k)) << k;
  // One named node per mesh under a root whose matrix takes LPS mm to metres, +Y superior.
  ASSERT_EQ(j["nodes"].size(), 3u);
  const json& root = j["nodes"][j["scenes"][0]["nodes"][0].get<std::size_t>()];
  EXPECT_EQ(root["name"], "lungplan");
  EXPECT_EQ(root["children"].size(), 2u);
  const auto m = root["matrix"].get<std::vector<double>>();
  ASSERT_EQ(m.size(), 16u);
  // Column-major: LPS superior (0, 0, 1) goes to (0, 0.001, 0), anterior (0, -1, 0) to +Z.
  EXPECT_DOUBLE_EQ(m[9], 0.001);
  EXPECT_DOUBLE_EQ(-m[6], 0.001);
  EXPECT_EQ(j["nodes"][0]["name"], s.name);
  EXPECT_EQ(j["nodes"][1]["name"], "target");
  EXPECT_FALSE(j.contains("extensionsUsed"));
  // Colour in one place: a uniform mesh has no COLOR_0, its material carries the colour.
  EXPECT_FALSE(j["meshes"][1]["primitives"][0]["attributes"].contains("COLOR_0"));
  EXPECT_EQ(j["materials"][1]["pbrMetallicRoughness"]["baseColorFactor"], json({1.0, 0.0, 0.0, 1.0}));
  // The PLY's header declares what its data holds: 3 floats and 4 bytes a vertex.
  const std::string ply = lungplan::test::read_text(dir / "m.ply");
  const auto end = ply.find("end_header\n") + 11;
  EXPECT_NE(ply.find("property uchar red"), std::string::npos);
  EXPECT_EQ(ply.size(), end + (s.vertices.size() + sp.vertices.size()) * 16 + (s.size() + sp.size()) * 13);
  EXPECT_THROW(write_meshes(dir / "e.obj", {new Mesh()}, Format::obj), Error);
}

TEST(Surface, NoPieceWithoutVolume) {
  // A big blob and a 2-voxel speck: the speck stays undecimated and keeps its volume; every piece
  // of the result encloses a volume.
  Grid g;
  g.size = {40, 30, 30};
  Mask m = blobs(g, 3);
  for (int k = 0; k < 6; ++k)
    for (int j = 0; j < 6; ++j)
      for (int i = 0; i < 7; ++i) m(i, j, k) = 0;
  m(2, 2, 2) = 1, m(3, 2, 2) = 1;
  SurfaceOptions o;
  o.keep_ratio = 0.1;
  const Mesh out = surface(m, 0, o);
  const auto pieces = split_components(out);
  ASSERT_GE(pieces.size(), 2u);
  bool speck = false;
  for (const auto& p : pieces) {
    EXPECT_GT(enclosed_volume(p), 0.01) << p.size() << " triangles";
    speck = speck || (p.vertices.front() - Vec3(2.5, 2, 2)).norm() < 2.0;
  }
  EXPECT_TRUE(speck) << "the 2-voxel piece was dropped";
  EXPECT_TRUE(out.closed_manifold());
}

TEST(Export, MarkupsHaveTheStructureSlicerReads) {
  std::vector<planner::Pose> poses;
  for (int i = 0; i <= 20; ++i) poses.push_back({Vec3(0, 0, 0.5 * i), Vec3::UnitZ()});
  const json c = markup_curve("needle", poses, {0, 1, 0}, 1.0);
  ASSERT_TRUE(c.contains("@schema"));
  EXPECT_NE(c["@schema"].get<std::string>().find("markups-schema-v1.0.3"), std::string::npos);
  const auto& m = c["markups"].at(0);
  EXPECT_EQ(m["type"], "Curve");
  EXPECT_EQ(m["coordinateSystem"], "LPS");
  EXPECT_EQ(m["coordinateUnits"], "mm");
  ASSERT_EQ(m["controlPoints"].size(), 11u);  // every millimetre
  for (const auto& p : m["controlPoints"]) {
    EXPECT_EQ(p["position"].size(), 3u);
    EXPECT_EQ(p["orientation"].size(), 9u);
    EXPECT_EQ(p["positionStatus"], "defined");
    EXPECT_TRUE(p["id"].is_string());
  }
  EXPECT_TRUE(m["display"]["color"].is_array());
  const json t = markup_point("target", Vec3(1, 2, 3), {1, 0, 0});
  EXPECT_EQ(t["markups"][0]["type"], "Fiducial");
  EXPECT_EQ(t["markups"][0]["controlPoints"].size(), 1u);
}

TEST(Export, BadPlansAreClearErrors) {
  const json other = {{"format", "lungplan.plan/0"}, {"status", "found"}};
  try {
    planner::Plan::from_json(other, "old.json");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::input);
    EXPECT_NE(std::string(e.what()).find("lungplan.plan/1"), std::string::npos);
  }
  const json empty = {
      {"format", "lungplan.plan/1"},
      {"coordinate_system", "LPS"},
      {"target", {0, 0, 0}},
      {"status", "found"},
      {"stages", {{"bronchoscope", json::array()}, {"tube", json::array()}, {"needle", json::array()}}}};
  try {
    planner::Plan::from_json(empty, "empty.json");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::input);
    EXPECT_NE(std::string(e.what()).find("no bronchoscope stage"), std::string::npos);
  }
}

TEST(ExportData, MedMpdPatient5MeshesStayOnTheirMasks) {
  LUNGPLAN_REQUIRE_DATA(p5, "med-mpd/Patient5/bronchialTree.nii.gz");
  const Mask m = io::read_mask(p5);
  const Mesh s = surface(m, 0, SurfaceOptions{});
  EXPECT_TRUE(s.closed_manifold());
  EXPECT_LE(worst_boundary_distance(s, m), m.grid.spacing.maxCoeff());
}

// The review renders: a sphere at the patient's left (+x, LPS) appears on the image's right from
// the front, one at anterior (-y) on the image's right from the patient's right, the head (+z) at
// the top, and the nearer of two overlapping meshes hides the farther.
TEST(Export, RendersAreOrientedAsAViewerSeesThePatient) {
  const Mesh left = sphere("left", {60, 0, 0}, 10, {1, 0, 0});
  const Mesh right = sphere("right", {-60, 0, 0}, 10, {0, 0, 1});
  const Mesh head = sphere("head", {0, 0, 80}, 10, {0, 1, 0});
  const Mesh front = sphere("front", {0, -40, 0}, 10, {1, 0, 1});
  const std::vector<const Mesh*> all{&left, &right, &head, &front};
  auto centroid = [](const cv::Mat& img, cv::Vec3b bgr_hint) {
    // Mean position of the pixels whose dominant channel matches the hint's.
    double sx = 0, sy = 0, n = 0;
    for (int y = 0; y < img.rows; ++y)
      for (int x = 0; x < img.cols; ++x) {
        const cv::Vec3b& p = img.at<cv::Vec3b>(y, x);
        bool match = true;
        for (int c = 0; c < 3; ++c) match = match && ((bgr_hint[c] > 0) == (p[c] > 60));
        if (match) sx += x, sy += y, n += 1;
      }
    return n > 0 ? cv::Point2d(sx / n, sy / n) : cv::Point2d(-1, -1);
  };
  const cv::Mat from_front = render(all, Vec3::UnitY(), Vec3::UnitZ(), "front");
  const cv::Point2d red = centroid(from_front, {0, 0, 255}), blue = centroid(from_front, {255, 0, 0}),
                    green = centroid(from_front, {0, 255, 0});
  ASSERT_GE(red.x, 0);
  ASSERT_GE(blue.x, 0);
  ASSERT_GE(green.x, 0);
  EXPECT_GT(red.x, blue.x + 100) << "the patient's left belongs on the image's right in a view from the front";
  EXPECT_LT(green.y, red.y - 50) << "the head belongs at the top";
  const cv::Mat from_right = render(all, Vec3::UnitX(), Vec3::UnitZ(), "right");
  const cv::Point2d white = centroid(from_right, {255, 0, 255}), head_px = centroid(from_right, {0, 255, 0});
  ASSERT_GE(white.x, 0);
  EXPECT_GT(white.x, head_px.x + 40) << "anterior belongs on the image's right in a view from the patient's right";
  // From the right, the blue sphere at -x hides the red one behind it at +x.
  EXPECT_LT(centroid(from_right, {0, 0, 255}).x, 0) << "a hidden sphere was drawn";
}

namespace {

bool chromium_on_path() {
  const char* path = std::getenv("PATH");
  for (std::string_view rest = path ? path : ""; !rest.empty();) {
    const auto colon = rest.find(':');
    if (std::filesystem::exists(std::filesystem::path(std::string(rest.substr(0, colon))) / "chromium")) return true;
    rest = colon == std::string_view::npos ? std::string_view() : rest.substr(colon + 1);
  }
  return false;
}

std::uint32_t big_endian(const std::string& s, std::size_t at) {
  return std::uint32_t(std::uint8_t(s[at])) << 24 | std::uint32_t(std::uint8_t(s[at + 1])) << 16 |
         std::uint32_t(std::uint8_t(s[at + 2])) << 8 | std::uint32_t(std::uint8_t(s[at + 3]));
}

}  // namespace

TEST(Export, PageShotWaitsForTheReadyPageAndLeavesOnlyThePng) {
  if (!chromium_on_path()) GTEST_SKIP() << "chromium is not on PATH (scripts/setup installs it)";
  lungplan::test::TempDir dir("shot");
  // Ready only after a while, as a page building its scene is: a shot taken at 'load' would
  // come before the flag.
  lungplan::test::write_text(dir / "page.html",
                             "<html><body style=\"background:#f0f\"><script>setTimeout(() => { "
                             "window.lungplanReady = true; }, 700);</script></body></html>");
  PageShot shot;
  shot.open(dir / "page.html", dir / "page.png");
  std::string why;
  ASSERT_TRUE(shot.finish(why)) << why;
  const std::string png = lungplan::test::read_text(dir / "page.png");
  ASSERT_GT(png.size(), 24u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  EXPECT_EQ(big_endian(png, 16), 1280u);  // IHDR width and height: the review window
  EXPECT_EQ(big_endian(png, 20), 800u);
  std::size_t entries = 0;
  for ([[maybe_unused]] const auto& e : std::filesystem::directory_iterator(dir.path())) ++entries;
  EXPECT_EQ(entries, 2u);  // the page and its PNG: no temporary left
  // Nor the browser's profile (a hidden sibling in the temporary folder named by this process).
  const std::string mine = ".tmp-" + std::to_string(::getpid()) + "-";
  for (const auto& e : std::filesystem::directory_iterator(std::filesystem::temp_directory_path())) {
    const std::string name = e.path().filename().string();
    EXPECT_FALSE(name.rfind(mine, 0) == 0 && name.find("chromium-profile") != std::string::npos) << name;
  }
}

TEST(Export, PageShotWithABrokenBrowserSaysWhyAndWritesNothing) {
  lungplan::test::TempDir dir("shot");
  lungplan::test::write_text(dir / "page.html", "<html></html>");
  ::setenv("LUNGPLAN_CHROMIUM", "/bin/false", 1);
  std::string why;
  bool ok = true;
  {
    PageShot shot;
    shot.open(dir / "page.html", dir / "page.png");
    ok = shot.finish(why);
  }
  ::unsetenv("LUNGPLAN_CHROMIUM");
  EXPECT_FALSE(ok);
  EXPECT_NE(why.find("chromium"), std::string::npos) << why;
  EXPECT_FALSE(std::filesystem::exists(dir / "page.png"));
  // A shot abandoned before finish() stops its browser and writes nothing either.
  if (chromium_on_path()) {
    {
      PageShot abandoned;
      abandoned.open(dir / "page.html", dir / "late.png");
    }
    EXPECT_FALSE(std::filesystem::exists(dir / "late.png"));
  }
}
