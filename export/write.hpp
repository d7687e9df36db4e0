#pragma once
// Mesh files through assimp: OBJ with materials, binary STL, binary PLY with vertex colours, and a
// GLB scene. Coordinates are LPS millimetres; the files say so where the format has a place for
// it (SPACE=LPS, as 3D Slicer writes and reads it, in OBJ, STL and PLY headers; the glTF asset's
// extras), so that Slicer loads them aligned with the CT without a transform.
#include <filesystem>
#include <string>
#include <vector>

#include "core/provenance.hpp"
#include "export/mesh.hpp"

namespace lungplan::exporter {

enum class Format { obj, stl, ply, glb };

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
