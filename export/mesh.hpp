#pragma once
// Triangle meshes for review: anatomy surfaces from masks and tubes along plans, in LPS mm.
#include <array>
#include <string>
#include <vector>

#include "core/grid.hpp"

namespace lungplan::exporter {

struct Mesh {
  std::string name;
  std::vector<Vec3> vertices;
  std::vector<std::array<int, 3>> triangles;      // counter-clockwise seen from outside
  std::vector<std::array<float, 3>> colours;      // per vertex, RGB in [0, 1] (may be empty)
  std::array<float, 3> colour{0.8f, 0.8f, 0.8f};  // the material's
  float opacity = 1.0f;

  std::size_t size() const { return triangles.size(); }
  bool has_vertex_colours() const { return colours.size() == vertices.size(); }
  void append(const Mesh& other);
  // Whether every edge is shared by exactly two triangles, in opposite directions.
  bool closed_manifold() const;
};

}  // namespace lungplan::exporter
