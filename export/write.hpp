#pragma once
// Mesh files: OBJ with materials, binary STL, binary PLY with byte vertex colours, and a GLB
// scene, each written to its specification (export/write.cpp says why not through assimp).
// Coordinates are LPS millimetres; the files say so where the format has a place for it
// (SPACE=LPS, as 3D Slicer writes and reads it, in OBJ, STL and PLY headers; the glTF asset's
// extras), so that Slicer loads them aligned with the CT without a transform. The GLB's root node
// carries gltf_from_lps_mm(), so generic glTF viewers see metres with +Y up.
#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include "core/provenance.hpp"
#include "export/mesh.hpp"

namespace lungplan::exporter {

enum class Format { obj, stl, ply, glb };

// The GLB root node's matrix (column-major, as glTF stores it): LPS millimetres to glTF metres,
// +X patient left, +Y superior, +Z anterior.
const std::array<double, 16>& gltf_from_lps_mm();

// Writes one file holding the meshes (atomically); for OBJ also its .mtl beside it.
// Returns the files written (names relative to the file's folder). A provenance goes into the
// file as a comment (OBJ, PLY) or the glTF asset's extras (GLB).
std::vector<std::string> write_meshes(const std::filesystem::path& path, const std::vector<const Mesh*>& meshes,
                                      Format format, const Provenance& provenance = {});

// Reads a mesh file back through assimp (for tests): total vertices and triangles.
struct Reloaded {
  std::size_t meshes = 0, vertices = 0, triangles = 0;
  bool vertex_colours = false;
};
Reloaded reload(const std::filesystem::path& path);

}  // namespace lungplan::exporter
