// The only file that includes assimp.
#include "export/write.hpp"

#include <cstring>
#include <fstream>
#include <memory>

#include <assimp/Exporter.hpp>
#include <assimp/Importer.hpp>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/json.hpp"

namespace lungplan::exporter {

namespace stdfs = std::filesystem;

namespace {

std::unique_ptr<aiScene> make_scene(const std::vector<const Mesh*>& meshes) {
  auto scene = std::make_unique<aiScene>();
  scene->mRootNode = new aiNode("lungplan");
  scene->mNumMeshes = unsigned(meshes.size());
  scene->mMeshes = new aiMesh*[meshes.size()];
  scene->mNumMaterials = unsigned(meshes.size());
  scene->mMaterials = new aiMaterial*[meshes.size()];
  scene->mRootNode->mNumMeshes = unsigned(meshes.size());
  scene->mRootNode->mMeshes = new unsigned[meshes.size()];
  for (std::size_t i = 0; i < meshes.size(); ++i) {
    const Mesh& m = *meshes[i];
    auto* am = new aiMesh();
    am->mName = aiString(m.name);
    am->mMaterialIndex = unsigned(i);
    am->mPrimitiveTypes = aiPrimitiveType_TRIANGLE;
    am->mNumVertices = unsigned(m.vertices.size());
    am->mVertices = new aiVector3D[m.vertices.size()];
    for (std::size_t v = 0; v < m.vertices.size(); ++v)
      am->mVertices[v] = aiVector3D(float(m.vertices[v].x()), float(m.vertices[v].y()), float(m.vertices[v].z()));
    // Smooth normals, for viewers that want them.
    std::vector<Vec3> normals(m.vertices.size(), Vec3::Zero());
    for (const auto& t : m.triangles) {
      const Vec3 n = (m.vertices[std::size_t(t[1])] - m.vertices[std::size_t(t[0])])
                         .cross(m.vertices[std::size_t(t[2])] - m.vertices[std::size_t(t[0])]);
      for (int v : t) normals[std::size_t(v)] += n;
    }
    am->mNormals = new aiVector3D[m.vertices.size()];
    for (std::size_t v = 0; v < m.vertices.size(); ++v) {
      const Vec3 n = normals[v].norm() > 0 ? Vec3(normals[v].normalized()) : Vec3::UnitZ();
      am->mNormals[v] = aiVector3D(float(n.x()), float(n.y()), float(n.z()));
    }
    am->mColors[0] = new aiColor4D[m.vertices.size()];
    for (std::size_t v = 0; v < m.vertices.size(); ++v) {
      const auto c = m.colours.size() == m.vertices.size() ? m.colours[v] : m.colour;
      am->mColors[0][v] = aiColor4D(c[0], c[1], c[2], m.opacity);
    }
    am->mNumFaces = unsigned(m.triangles.size());
    am->mFaces = new aiFace[m.triangles.size()];
    for (std::size_t f = 0; f < m.triangles.size(); ++f) {
      am->mFaces[f].mNumIndices = 3;
      am->mFaces[f].mIndices = new unsigned[3];
      for (int k = 0; k < 3; ++k) am->mFaces[f].mIndices[k] = unsigned(m.triangles[f][std::size_t(k)]);
    }
    scene->mMeshes[i] = am;
    auto* mat = new aiMaterial();
    const aiString name(m.name);
    mat->AddProperty(&name, AI_MATKEY_NAME);
    const aiColor3D diffuse(m.colour[0], m.colour[1], m.colour[2]);
    mat->AddProperty(&diffuse, 1, AI_MATKEY_COLOR_DIFFUSE);
    const float opacity = m.opacity;
    mat->AddProperty(&opacity, 1, AI_MATKEY_OPACITY);
    scene->mMaterials[i] = mat;
    scene->mRootNode->mMeshes[i] = unsigned(i);
  }
  return scene;
}

std::string read_all(const stdfs::path& p) { return fs::read_text(p); }

void write_all(const stdfs::path& p, const std::string& s) {
  std::ofstream out(p, std::ios::binary);
  out.write(s.data(), std::streamsize(s.size()));
  if (!out) throw_input("cannot write '" + p.string() + "' (disk full or read-only?)");
}

// Says LPS in the file where its format allows, and where it came from (STL's 80-byte header has
// room for neither settings nor version).
void mark_lps(const stdfs::path& tmp, Format format, const Provenance& provenance) {
  std::string s = read_all(tmp);
  const std::string origin = provenance.empty() ? "" : "lungplan provenance " + provenance.to_json().dump() + "\n";
  switch (format) {
    case Format::obj:
      s = "# SPACE=LPS (lungplan: coordinates are LPS millimetres, aligned with the CT)\n" +
          (origin.empty() ? "" : "# " + origin) + s;
      break;
    case Format::ply: {
      const auto nl = s.find('\n', s.find("format"));
      if (nl != std::string::npos)
        s.insert(nl + 1, "comment SPACE=LPS lungplan: coordinates are LPS millimetres\n" +
                             (origin.empty() ? "" : "comment " + origin));
      break;
    }
    case Format::stl: {
      const char header[] = "SPACE=LPS lungplan: LPS millimetres";
      std::memset(s.data(), ' ', std::min<std::size_t>(80, s.size()));
      std::memcpy(s.data(), header, sizeof header - 1);
      break;
    }
    case Format::glb: {
      // GLB: a 12-byte header, then a JSON chunk (length, type, data padded to 4 with spaces).
      if (s.size() < 20 || s.compare(0, 4, "glTF") != 0) break;
      std::uint32_t json_len;
      std::memcpy(&json_len, s.data() + 12, 4);
      json j = json::parse(s.substr(20, json_len));
      j["asset"]["extras"] = {{"coordinate_system", "LPS"},
                              {"units", "mm"},
                              {"note", "lungplan: coordinates are LPS millimetres, aligned with the CT"}};
      if (!provenance.empty()) j["asset"]["extras"]["provenance"] = provenance.to_json();
      std::string text = j.dump();
      while (text.size() % 4) text.push_back(' ');
      std::string out = s.substr(0, 12);
      const auto len = std::uint32_t(text.size());
      out.append(reinterpret_cast<const char*>(&len), 4);
      out.append(s, 16, 4);  // chunk type "JSON"
      out += text;
      out += s.substr(20 + json_len);
      const auto total = std::uint32_t(out.size());
      std::memcpy(out.data() + 8, &total, 4);
      s = out;
      break;
    }
  }
  write_all(tmp, s);
}

}  // namespace

std::vector<std::string> write_meshes(const stdfs::path& path, const std::vector<const Mesh*>& meshes, Format format,
                                      const Provenance& provenance) {
  if (meshes.empty()) throw_internal("no meshes to write to " + path.string());
  for (const Mesh* m : meshes)
    if (m->triangles.empty()) throw_input("mesh '" + m->name + "' is empty (its mask has no voxels)");
  const auto scene = make_scene(meshes);
  const char* id = format == Format::obj   ? "obj"
                   : format == Format::stl ? "stlb"
                   : format == Format::ply ? "plyb"
                                           : "glb2";
  std::vector<std::string> files{path.filename().string()};
  fs::ensure_dir(path.parent_path());
  Assimp::Exporter exporter;
  // OBJ writes its .mtl under the name it is given: export under the final stem in a temporary
  // folder, then move both files into place.
  const stdfs::path tmp_dir = fs::temp_sibling(path);
  fs::ensure_dir(tmp_dir);
  // The temporary folder goes however this ends (a full disk fails any step below).
  struct RemoveDir {
    const stdfs::path& dir;
    ~RemoveDir() {
      std::error_code ec;
      stdfs::remove_all(dir, ec);
    }
  } remove_dir{tmp_dir};
  const stdfs::path tmp = tmp_dir / path.filename();
  if (exporter.Export(scene.get(), id, tmp.string(), aiProcess_ValidateDataStructure) != AI_SUCCESS)
    throw_input("assimp could not write '" + path.string() + "': " + exporter.GetErrorString());
  mark_lps(tmp, format, provenance);
  if (format == Format::obj) {
    const stdfs::path mtl = tmp_dir / (path.stem().string() + ".mtl");
    if (stdfs::exists(mtl)) {
      stdfs::rename(mtl, path.parent_path() / mtl.filename());
      files.push_back(mtl.filename().string());
    }
  }
  stdfs::rename(tmp, path);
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
