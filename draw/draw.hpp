#pragma once
// The drawing kit of every stage that draws (OpenCV): slices of a volume with its masks
// overlaid, the airway tree by lobe, titles, panels side by side and PNG files. Stage QC images
// (segmentation/qc.cpp), the review sheets (export/) and the atlas's lobe views (cohort/) use it.
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/tree.hpp"
#include "core/volume.hpp"

namespace lungplan::draw {

// A grid's extent in world coordinates (the box around its voxel centres).
struct WorldBox {
  Vec3 lo, hi;
};
WorldBox world_box(const Grid& g);

// What a slice shows; null layers are left out.
struct SliceLayers {
  const CtVolume* ct = nullptr;
  const Mask* lungs = nullptr;
  const Mask* airways = nullptr;
  const Mask* vessels = nullptr;
  const Mask* fissures = nullptr;
  const FloatVolume* risk = nullptr;
};

// The view of a slice: pixel (col, row) shows world origin + u * col * px + v * row * px.
struct SliceView {
  cv::Mat image;
  Vec3 origin = Vec3::Zero(), u = Vec3::UnitX(), v = Vec3::UnitY();
  double px = 1;
  cv::Point project(const Vec3& p) const { return {int((p - origin).dot(u) / px), int((p - origin).dot(v) / px)}; }
};

// A slice through `centre` spanned by unit world axes u (columns) and v (rows), covering the grid.
SliceView render_slice(const SliceLayers& layers, const Grid& grid, const Vec3& centre, const Vec3& u, const Vec3& v);

// The airway tree's centrelines projected on the grid's extent, front (patient right on the
// left) and side views, each edge drawn as wide as its lumen and coloured by its `lobe` (central
// airways grey), each lobar bronchus's start ringed and named; `title` above.
cv::Mat tree_by_lobe(const Tree& tree, const Grid& grid, const std::string& title);
// Its colours in words, for the title: "RUL red, RML orange, ...".
std::string lobe_colour_legend();

// The image under a title bar; a title wider than the image is broken after its commas.
cv::Mat titled(const cv::Mat& img, const std::string& title);
cv::Mat side_by_side(const std::vector<cv::Mat>& panels);
void write_png(const std::filesystem::path& path, const cv::Mat& img);

}  // namespace lungplan::draw
