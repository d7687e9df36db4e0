// Mesh files, written here: assimp 5.2 writes PLY colours as floats under a header that declares
// bytes, and its glTF multiplies vertex colours into the material's and puts every mesh in one
// node, so each format is written to its specification by this file. assimp only reads files
// back, for tests.
#include "export/write.hpp"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

#include <assimp/Importer.hpp>
#include <assimp/scene.h>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/json.hpp"

namespace lungplan::exporter {

namespace stdfs = std::filesystem;

const std::array<double, 16>& gltf_from_lps_mm() {
  // Column-major (glTF's order): x' = L / 1000, y' = S / 1000, z' = -P / 1000 = A / 1000.
  static const std::array<double, 16> m{0.001, 0, 0, 0, 0, 0, -0.001, 0, 0, 0.001, 0, 0, 0, 0, 0, 1};
  return m;
}

namespace {

std::string origin_line(const Provenance& provenance) {
  return provenance.empty() ? "" : "lungplan provenance " + provenance.to_json().dump();
}

std::uint8_t byte(float v) { return std::uint8_t(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f)); }

std::array<float, 3> vertex_colour(const Mesh& m, std::size_t v) {
  return m.has_vertex_colours() ? m.colours[v] : m.colour;
}

// Unit normals per vertex, area-weighted from the triangles; +Z where a vertex has none.
std::vector<std::array<float, 3>> vertex_normals(const Mesh& m) {
  std::vector<Vec3> sum(m.vertices.size(), Vec3::Zero());
  for (const auto& t : m.triangles) {
    const Vec3 n = (m.vertices[std::size_t(t[1])] - m.vertices[std::size_t(t[0])])
                       .cross(m.vertices[std::size_t(t[2])] - m.vertices[std::size_t(t[0])]);
    for (int v : t) sum[std::size_t(v)] += n;
  }
  std::vector<std::array<float, 3>> out(sum.size());
  for (std::size_t v = 0; v < sum.size(); ++v) {
    const Vec3 n = sum[v].norm() > 1e-12 ? Vec3(sum[v].normalized()) : Vec3::UnitZ();
    out[v] = {float(n.x()), float(n.y()), float(n.z())};
    // In float the length must stay within glTF's tolerance of 1.
    const float len = std::sqrt(out[v][0] * out[v][0] + out[v][1] * out[v][1] + out[v][2] * out[v][2]);
    for (auto& c : out[v]) c /= len;
  }
  return out;
}

template <class T>
void put(std::string& s, T v) {
  s.append(reinterpret_cast<const char*>(&v), sizeof v);
}

std::string fixed(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

// OBJ: one object per mesh with its material (colour and opacity in the .mtl beside it); vertex
// colours as a seventh to ninth number on `v` lines where a mesh has them (MeshLab, Blender).
void write_obj(const stdfs::path& path, const std::vector<const Mesh*>& meshes, const Provenance& provenance,
               fs::AtomicFile& mtl_file) {
  const std::string mtl_name = path.stem().string() + ".mtl";
  std::string obj = "# SPACE=LPS (lungplan: coordinates are LPS millimetres, aligned with the CT)\n";
  if (const auto o = origin_line(provenance); !o.empty()) obj += "# " + o + "\n";
  obj += "mtllib " + mtl_name + "\n";
  std::string mtl = "# lungplan materials for " + path.filename().string() + "\n";
  std::size_t base = 1;
  for (const Mesh* m : meshes) {
    obj += "o " + m->name + "\nusemtl " + m->name + "\n";
    const bool coloured = m->has_vertex_colours();
    for (std::size_t v = 0; v < m->vertices.size(); ++v) {
      const Vec3& p = m->vertices[v];
      obj += "v " + fixed(p.x()) + " " + fixed(p.y()) + " " + fixed(p.z());
      if (coloured)
        obj += " " + fixed(m->colours[v][0]) + " " + fixed(m->colours[v][1]) + " " + fixed(m->colours[v][2]);
      obj += "\n";
    }
    for (const auto& t : m->triangles)
      obj += "f " + std::to_string(base + std::size_t(t[0])) + " " + std::to_string(base + std::size_t(t[1])) + " " +
             std::to_string(base + std::size_t(t[2])) + "\n";
    base += m->vertices.size();
    mtl += "newmtl " + m->name + "\nKd " + fixed(m->colour[0]) + " " + fixed(m->colour[1]) + " " + fixed(m->colour[2]) +
           "\nd " + fixed(m->opacity) + "\nillum 1\n";
  }
  fs::write_text_atomic(path, obj);
  errno = 0;
  std::ofstream out(mtl_file.path(), std::ios::binary);
  out << mtl;
  out.flush();
  if (!out) throw_write_failed(mtl_file.final_path().string(), errno);
}

// Binary STL: triangles only (the format has no colours); the 80-byte header says LPS.
std::string stl_bytes(const std::vector<const Mesh*>& meshes) {
  std::string s(80, ' ');
  const std::string header = "SPACE=LPS lungplan: LPS millimetres";
  s.replace(0, header.size(), header);
  std::uint32_t n = 0;
  for (const Mesh* m : meshes) n += std::uint32_t(m->triangles.size());
  put(s, n);
  for (const Mesh* m : meshes)
    for (const auto& t : m->triangles) {
      const Vec3 &a = m->vertices[std::size_t(t[0])], &b = m->vertices[std::size_t(t[1])],
                 &c = m->vertices[std::size_t(t[2])];
      const Vec3 cr = (b - a).cross(c - a);
      const Vec3 nrm = cr.norm() > 1e-12 ? Vec3(cr.normalized()) : Vec3::Zero();
      for (const Vec3* v : {&nrm, &a, &b, &c})
        for (int k = 0; k < 3; ++k) put(s, float((*v)[k]));
      put(s, std::uint16_t(0));
    }
  return s;
}

// Binary little-endian PLY: float x y z, uchar red green blue alpha per vertex (what VTK, 3D
// Slicer and MeshLab read as colours), and a face list of int indices.
std::string ply_bytes(const std::vector<const Mesh*>& meshes, const Provenance& provenance) {
  std::size_t nv = 0, nf = 0;
  for (const Mesh* m : meshes) nv += m->vertices.size(), nf += m->triangles.size();
  std::string s = "ply\nformat binary_little_endian 1.0\ncomment SPACE=LPS lungplan: coordinates are LPS millimetres\n";
  if (const auto o = origin_line(provenance); !o.empty()) s += "comment " + o + "\n";
  for (const Mesh* m : meshes) s += "comment object " + m->name + "\n";
  s += "element vertex " + std::to_string(nv) +
       "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
       "property uchar blue\nproperty uchar alpha\nelement face " +
       std::to_string(nf) + "\nproperty list uchar int vertex_indices\nend_header\n";
  for (const Mesh* m : meshes)
    for (std::size_t v = 0; v < m->vertices.size(); ++v) {
      for (int k = 0; k < 3; ++k) put(s, float(m->vertices[v][k]));
      const auto c = vertex_colour(*m, v);
      for (float x : {c[0], c[1], c[2], m->opacity}) put(s, byte(x));
    }
  std::int32_t base = 0;
  for (const Mesh* m : meshes) {
    for (const auto& t : m->triangles) {
      put(s, std::uint8_t(3));
      for (int k : t) put(s, std::int32_t(base + k));
    }
    base += std::int32_t(m->vertices.size());
  }
  return s;
}

// GLB (glTF 2.0 binary). Positions stay LPS millimetres; the root node's matrix takes them to
// glTF's metres with +Y up (superior) and +Z toward the viewer (anterior), and its inverse back.
// Colour lives in one place: the material's baseColorFactor, or, for a mesh shaded per vertex
// (the needle's risk), COLOR_0 under a white material. One named node per mesh.
// Long because glTF's JSON and its binary buffer are laid out together: each accessor's offsets
// are where its data is being written in the buffer.
std::string glb_bytes(const std::vector<const Mesh*>& meshes, const Provenance& provenance) {
  std::string bin;
  json accessors = json::array(), views = json::array(), gmeshes = json::array(), materials = json::array(),
       nodes = json::array(), children = json::array();
  const auto add_view = [&](const std::string& data, int target) {
    while (bin.size() % 4) bin.push_back('\0');
    views.push_back({{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", data.size()}, {"target", target}});
    bin += data;
    return int(views.size()) - 1;
  };
  for (const Mesh* m : meshes) {
    std::string pos, nrm, col, idx;
    // Bounds of the float values written (the validator compares them), taken over the floats
    // themselves so that no build's optimiser can skip the rounding.
    std::array<float, 3> lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
    for (const auto& v : m->vertices)
      for (int k = 0; k < 3; ++k) {
        const float f = float(v[k]);
        lo[std::size_t(k)] = std::min(lo[std::size_t(k)], f), hi[std::size_t(k)] = std::max(hi[std::size_t(k)], f);
        put(pos, f);
      }
    for (const auto& n : vertex_normals(*m))
      for (float c : n) put(nrm, c);
    for (const auto& t : m->triangles)
      for (int v : t) put(idx, std::uint32_t(v));
    const bool per_vertex = m->has_vertex_colours();
    json attributes = json::object();
    accessors.push_back({{"bufferView", add_view(pos, 34962)},
                         {"componentType", 5126},
                         {"count", m->vertices.size()},
                         {"type", "VEC3"},
                         {"min", {double(lo[0]), double(lo[1]), double(lo[2])}},
                         {"max", {double(hi[0]), double(hi[1]), double(hi[2])}}});
    attributes["POSITION"] = accessors.size() - 1;
    accessors.push_back({{"bufferView", add_view(nrm, 34962)},
                         {"componentType", 5126},
                         {"count", m->vertices.size()},
                         {"type", "VEC3"}});
    attributes["NORMAL"] = accessors.size() - 1;
    if (per_vertex) {
      for (const auto& c : m->colours)
        for (float x : c) put(col, std::clamp(x, 0.0f, 1.0f));
      accessors.push_back({{"bufferView", add_view(col, 34962)},
                           {"componentType", 5126},
                           {"count", m->vertices.size()},
                           {"type", "VEC3"}});
      attributes["COLOR_0"] = accessors.size() - 1;
    }
    accessors.push_back({{"bufferView", add_view(idx, 34963)},
                         {"componentType", 5125},
                         {"count", 3 * m->triangles.size()},
                         {"type", "SCALAR"}});
    const std::array<float, 3> base = per_vertex ? std::array<float, 3>{1, 1, 1} : m->colour;
    json material = {{"name", m->name},
                     {"pbrMetallicRoughness",
                      {{"baseColorFactor", {base[0], base[1], base[2], m->opacity}},
                       {"metallicFactor", 0.0},
                       {"roughnessFactor", 0.8}}}};
    if (m->opacity < 1.0f) material["alphaMode"] = "BLEND", material["doubleSided"] = true;
    materials.push_back(material);
    gmeshes.push_back({{"name", m->name},
                       {"primitives", json::array({{{"attributes", attributes},
                                                    {"indices", accessors.size() - 1},
                                                    {"material", materials.size() - 1},
                                                    {"mode", 4}}})}});
    nodes.push_back({{"name", m->name}, {"mesh", gmeshes.size() - 1}});
    children.push_back(nodes.size() - 1);
  }
  while (bin.size() % 4) bin.push_back('\0');
  const auto& matrix = gltf_from_lps_mm();
  nodes.push_back({{"name", "lungplan"}, {"matrix", matrix}, {"children", children}});
  json extras = {{"coordinate_system", "LPS"},
                 {"units", "mm"},
                 {"note",
                  "vertex positions are LPS millimetres, aligned with the CT; the root node 'lungplan' maps them to "
                  "glTF metres with +Y superior and +Z anterior, and its inverse maps the scene back to LPS mm"},
                 {"root_node_matrix", matrix}};
  if (!provenance.empty()) extras["provenance"] = provenance.to_json();
  json j = {{"asset", {{"version", "2.0"}, {"generator", "lungplan"}, {"extras", extras}}},
            {"scene", 0},
            {"scenes", json::array({{{"name", "lungplan"}, {"nodes", json::array({nodes.size() - 1})}}})},
            {"nodes", nodes},
            {"meshes", gmeshes},
            {"materials", materials},
            {"accessors", accessors},
            {"bufferViews", views},
            {"buffers", json::array({{{"byteLength", bin.size()}}})}};
  std::string text = j.dump();
  while (text.size() % 4) text.push_back(' ');
  std::string s = "glTF";
  put(s, std::uint32_t(2));
  put(s, std::uint32_t(12 + 8 + text.size() + 8 + bin.size()));
  put(s, std::uint32_t(text.size()));
  s += "JSON";
  s += text;
  put(s, std::uint32_t(bin.size()));
  s.append("BIN\0", 4);
  s += bin;
  return s;
}

}  // namespace

std::vector<std::string> write_meshes(const stdfs::path& path, const std::vector<const Mesh*>& meshes, Format format,
                                      const Provenance& provenance) {
  if (meshes.empty()) throw_internal("no meshes to write to " + path.string());
  for (const Mesh* m : meshes)
    if (m->triangles.empty()) throw_input("mesh '" + m->name + "' is empty (its mask has no voxels)");
  fs::ensure_dir(path.parent_path());
  std::vector<std::string> files{path.filename().string()};
  switch (format) {
    case Format::obj: {
      // The .mtl is written first and committed after the .obj that names it.
      fs::AtomicFile mtl(path.parent_path() / (path.stem().string() + ".mtl"));
      write_obj(path, meshes, provenance, mtl);
      mtl.commit();
      files.push_back(mtl.final_path().filename().string());
      break;
    }
    case Format::stl:
      fs::write_text_atomic(path, stl_bytes(meshes));
      break;
    case Format::ply:
      fs::write_text_atomic(path, ply_bytes(meshes, provenance));
      break;
    case Format::glb:
      fs::write_text_atomic(path, glb_bytes(meshes, provenance));
      break;
  }
  return files;
}

Reloaded reload(const stdfs::path& path) {
  Assimp::Importer importer;
  const aiScene* s = importer.ReadFile(path.string(), 0);
  if (!s) throw_input("assimp cannot read '" + path.string() + "': " + importer.GetErrorString());
  Reloaded r;
  r.meshes = s->mNumMeshes;
  for (unsigned i = 0; i < s->mNumMeshes; ++i) {
    r.vertices += s->mMeshes[i]->mNumVertices;
    r.triangles += s->mMeshes[i]->mNumFaces;
    r.vertex_colours |= s->mMeshes[i]->HasVertexColors(0);
  }
  return r;
}

}  // namespace lungplan::exporter
