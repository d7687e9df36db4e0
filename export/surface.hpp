#pragma once
// Surfaces of binary masks at the mask's resolution. The triangle table is built, not typed in:
// per cube, the crossings on each face are joined by marching-squares rules (an ambiguous face
// keeps its inside corners apart, the same way from both cubes that share it) into closed loops,
// and each loop is fanned into triangles; so the surface of a mask is closed and manifold. Then
// Taubin smoothing (shrink-free) and decimation with CGAL's edge collapse.
#include "core/volume.hpp"
#include "export/mesh.hpp"

namespace lungplan::exporter {

struct SurfaceOptions {
  int smoothing_iterations = 3;
  double keep_ratio = 0.25;  // fraction of triangles kept by decimation (1 = none)
  bool cgal = false;         // decimate with CGAL's edge collapse instead of the fast quadric one
};

// The surface of the voxels where mask == label (label 0: any nonzero voxel).
Mesh extract_surface(const Mask& mask, int label = 0);
// Shrink-free Laplacian smoothing (Taubin's lambda|mu), vertices stay near the surface.
void smooth(Mesh& m, int iterations);
// Decimates with CGAL (Surface_mesh_simplification: shortest edges first, midpoint placement
// bounded by normal change).
void decimate(Mesh& m, double keep_ratio);
// The same job about ten times faster: quadric-error edge collapse with the link condition and
// no face turning over (fast_decimate.cpp).
void decimate_fast(Mesh& m, double keep_ratio);
// Extract, smooth and decimate. Connected pieces under kKeepUndecimated triangles are not
// decimated, and no piece enclosing less than a hundredth of a voxel is kept, so every piece of
// the result is a solid.
inline constexpr std::size_t kKeepUndecimated = 400;
Mesh surface(const Mask& mask, int label, const SurfaceOptions& options);
// The mesh's connected pieces (triangles joined through shared vertices), each its own mesh.
std::vector<Mesh> split_components(const Mesh& m);
// Volume enclosed by a closed mesh (positive when its triangles face outward), mm^3.
double enclosed_volume(const Mesh& m);

}  // namespace lungplan::exporter
