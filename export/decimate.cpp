// Decimation with CGAL (Surface_mesh_simplification); the only file that includes CGAL.
#include <CGAL/Simple_cartesian.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Bounded_normal_change_placement.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Count_ratio_stop_predicate.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Edge_length_cost.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Midpoint_placement.h>
#include <CGAL/Surface_mesh_simplification/edge_collapse.h>

#include "export/surface.hpp"

namespace lungplan::exporter {

namespace SMS = CGAL::Surface_mesh_simplification;
using Kernel = CGAL::Simple_cartesian<double>;
using SurfaceMesh = CGAL::Surface_mesh<Kernel::Point_3>;

void decimate(Mesh& m, double keep_ratio) {
  if (m.triangles.size() < 100 || keep_ratio >= 1.0) return;
  SurfaceMesh sm;
  std::vector<SurfaceMesh::Vertex_index> vi;
  vi.reserve(m.vertices.size());
  for (const auto& v : m.vertices) vi.push_back(sm.add_vertex(Kernel::Point_3(v.x(), v.y(), v.z())));
  for (const auto& t : m.triangles) sm.add_face(vi[std::size_t(t[0])], vi[std::size_t(t[1])], vi[std::size_t(t[2])]);
  SMS::Count_ratio_stop_predicate<SurfaceMesh> stop(keep_ratio);
  // Shortest edges first, collapsed to their midpoints, refusing collapses that flip a face: the
  // mask's staircase is what goes, the shape stays.
  SMS::edge_collapse(sm, stop,
                     CGAL::parameters::get_cost(SMS::Edge_length_cost<SurfaceMesh>())
                         .get_placement(SMS::Bounded_normal_change_placement<SMS::Midpoint_placement<SurfaceMesh>>()));
  sm.collect_garbage();
  Mesh out;
  out.name = m.name;
  out.colour = m.colour;
  out.opacity = m.opacity;
  std::vector<int> index(sm.number_of_vertices() + sm.number_of_removed_vertices(), -1);
  for (auto v : sm.vertices()) {
    const auto& p = sm.point(v);
    index[std::size_t(v.idx())] = int(out.vertices.size());
    out.vertices.emplace_back(p.x(), p.y(), p.z());
  }
  for (auto f : sm.faces()) {
    std::array<int, 3> t{};
    int q = 0;
    for (auto v : CGAL::vertices_around_face(sm.halfedge(f), sm)) t[std::size_t(q++ % 3)] = index[std::size_t(v.idx())];
    out.triangles.push_back(t);
  }
  m = std::move(out);
}

}  // namespace lungplan::exporter
