// Segmentation QC images: orthogonal slices with the masks overlaid, and an airway projection,
// drawn with the drawing kit (draw/draw.hpp).
#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/fs.hpp"
#include "draw/draw.hpp"
#include "segmentation/segment.hpp"

namespace lungplan::segmentation {

namespace {

using draw::side_by_side;
using draw::SliceLayers;
using draw::SliceView;
using draw::titled;
using draw::world_box;
using draw::WorldBox;

cv::Mat plane(const CtVolume* ct, const Result& r, const Vec3& centre, const Vec3& u, const Vec3& v) {
  SliceLayers layers;
  layers.ct = ct;
  layers.lungs = r.lungs.empty() ? nullptr : &r.lungs;
  layers.airways = r.airways.empty() ? nullptr : &r.airways;
  layers.vessels = r.vessels.empty() ? nullptr : &r.vessels;
  layers.fissures = r.fissures.empty() ? nullptr : &r.fissures;
  layers.risk = r.risk.empty() ? nullptr : &r.risk;
  const Grid& g = r.lungs.empty() ? r.airways.grid : r.lungs.grid;
  SliceView view = draw::render_slice(layers, g, centre, u, v);
  // A cross marks the centre the slices go through.
  cv::drawMarker(view.image, view.project(centre), {0, 255, 0}, cv::MARKER_CROSS, 18, 1, cv::LINE_AA);
  return view.image;
}

// Airways projected along one world axis, coloured by depth; lungs in grey behind.
cv::Mat projection(const Result& r, const Vec3& u, const Vec3& v, const std::string& title) {
  const Grid& g = r.airways.grid;
  const WorldBox box = world_box(g);
  auto extent = [&](const Vec3& axis) { return std::abs(axis.dot(box.hi - box.lo)); };
  const double px = std::max(extent(u), extent(v)) / 512.0;
  const int w = std::max(1, int(extent(u) / px)), h = std::max(1, int(extent(v) / px));
  const Vec3 n = u.cross(v);
  const Vec3 origin = 0.5 * (box.lo + box.hi) - u * (0.5 * w * px) - v * (0.5 * h * px);
  cv::Mat depth(h, w, CV_32F, cv::Scalar(-1e30f)), lung(h, w, CV_8U, cv::Scalar(0));
  const double dmin = std::min(n.dot(box.lo), n.dot(box.hi));
  const double drange = std::abs(n.dot(box.hi - box.lo)) + 1e-9;
  // Half the extent of a voxel along u and v (a little less, so that neighbours do not overlap).
  const Mat3 m = g.index_to_world_matrix();
  const auto half = [&](const Vec3& axis) { return 0.499 * (m.transpose() * axis).cwiseAbs().sum(); };
  const double hu = half(u), hv = half(v);
  for (std::int64_t k = 0; k < g.size[2]; ++k)
    for (std::int64_t j = 0; j < g.size[1]; ++j)
      for (std::int64_t i = 0; i < g.size[0]; ++i) {
        const std::size_t idx = g.linear(i, j, k);
        const bool a = r.airways.data[idx] != 0, l = !r.lungs.empty() && r.lungs.data[idx] != 0 && (i + j + k) % 3 == 0;
        if (!a && !l) continue;
        const Vec3 p = g.to_world(i, j, k) - origin;
        // The voxel's whole footprint, so that slices thicker than a pixel leave no gaps.
        const int c0 = std::max(0, int(std::floor((p.dot(u) - hu) / px))),
                  c1 = std::min(w - 1, int(std::floor((p.dot(u) + hu) / px)));
        const int r0 = std::max(0, int(std::floor((p.dot(v) - hv) / px))),
                  r1 = std::min(h - 1, int(std::floor((p.dot(v) + hv) / px)));
        const float d = float((n.dot(p + origin) - dmin) / drange);
        for (int row = r0; row <= r1; ++row)
          for (int col = c0; col <= c1; ++col) {
            if (l) lung.at<uchar>(row, col) = 1;
            if (a) depth.at<float>(row, col) = std::max(depth.at<float>(row, col), d);
          }
      }
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int row = 0; row < h; ++row)
    for (int col = 0; col < w; ++col) {
      cv::Vec3b& out = img.at<cv::Vec3b>(row, col);
      if (lung.at<uchar>(row, col)) out = cv::Vec3b(60, 60, 60);
      const float d = depth.at<float>(row, col);
      if (d > -1e29f) out = cv::Vec3b(uchar(40 + 100 * d), uchar(150 + 100 * d), 255);
    }
  return titled(img, title);
}

}  // namespace

std::vector<std::string> write_qc(const std::filesystem::path& dir, const CtVolume* ct, const Result& r,
                                  const std::vector<std::pair<std::string, Vec3>>& centres) {
  fs::ensure_dir(dir);
  std::vector<std::string> files;
  const Vec3 x = Vec3::UnitX(), y = Vec3::UnitY(), down = -Vec3::UnitZ();
  Result view;  // masks may be missing (a failure before they exist)
  const Grid& g = ct ? ct->grid : r.airways.grid;
  auto or_empty = [&](const Mask& m) { return m.empty() ? Mask(g, 0) : m.clone(); };
  view.lungs = or_empty(r.lungs);
  view.airways = or_empty(r.airways);
  view.vessels = r.vessels.empty() ? Mask() : r.vessels.clone();
  view.fissures = r.fissures.empty() ? Mask() : r.fissures.clone();
  view.risk = r.risk.empty() ? FloatVolume() : r.risk.clone();
  for (const auto& [name, c] : centres) {
    // Radiological convention: patient right on the image's left, anterior (axial) and head (coronal,
    // sagittal) at the top.
    const cv::Mat img = side_by_side({titled(plane(ct, view, c, x, y), name + " axial"),
                                      titled(plane(ct, view, c, x, down), name + " coronal"),
                                      titled(plane(ct, view, c, y, down), name + " sagittal")});
    const std::string file = name + "_slices.png";
    draw::write_png(dir / file, img);
    files.push_back(file);
  }
  if (!r.airways.empty() && std::any_of(r.airways.data.begin(), r.airways.data.end(), [](auto v) { return v != 0; })) {
    const cv::Mat img = side_by_side(
        {projection(view, x, down, "airways, front view"), projection(view, y, down, "airways, side view")});
    draw::write_png(dir / "airway_projection.png", img);
    files.push_back("airway_projection.png");
  }
  return files;
}

}  // namespace lungplan::segmentation
