// A 3D Slicer scene (.mrml) that loads the CT, every model with its colour and opacity, and the
// plan's markups in one step.
#include <cstdio>

#include "export/page.hpp"
#include "export/scene.hpp"

namespace lungplan::exporter {

namespace {

std::string triple(std::array<float, 3> c) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.4g %.4g %.4g", c[0], c[1], c[2]);
  return buf;
}

}  // namespace

std::string slicer_scene(const std::vector<SceneModel>& models, const std::vector<SceneMarkup>& markups,
                         const std::string& ct_file) {
  std::string x = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n";
  x += "<!-- lungplan: open in 3D Slicer with File > Add Data (or drag it in); coordinates are LPS mm -->\n";
  x += "<MRML version=\"Slicer4.4.0\" userTags=\"\">\n";
  int n = 0;
  const auto node = [&](const std::string& tag, const std::string& id, const std::string& attributes) {
    x += " <" + tag + " id=\"" + id + "\" " + attributes + "></" + tag + ">\n";
  };
  if (!ct_file.empty()) {
    ++n;
    const std::string s = "vtkMRMLVolumeArchetypeStorageNode" + std::to_string(n),
                      d = "vtkMRMLScalarVolumeDisplayNode" + std::to_string(n),
                      v = "vtkMRMLScalarVolumeNode" + std::to_string(n);
    node("VolumeArchetypeStorage", s,
         "name=\"CTStorage\" fileName=\"" + markup_escape(ct_file) + "\" centerImage=\"0\"");
    node("VolumeDisplay", d,
         "name=\"CTDisplay\" colorNodeID=\"vtkMRMLColorTableNodeGrey\" autoWindowLevel=\"0\" window=\"1500\" "
         "level=\"-500\"");
    node("Volume", v,
         "name=\"CT\" storageNodeRef=\"" + s + "\" displayNodeRef=\"" + d + "\" references=\"display:" + d +
             ";storage:" + s + ";\"");
  }
  for (const auto& m : models) {
    ++n;
    const std::string s = "vtkMRMLModelStorageNode" + std::to_string(n),
                      d = "vtkMRMLModelDisplayNode" + std::to_string(n), id = "vtkMRMLModelNode" + std::to_string(n);
    node("ModelStorage", s,
         "name=\"" + markup_escape(m.name) + "Storage\" fileName=\"" + markup_escape(m.file) +
             "\" coordinateSystem=\"LPS\"");
    char opacity[32];
    std::snprintf(opacity, sizeof opacity, "%.3g", m.opacity);
    node("ModelDisplay", d,
         "name=\"" + markup_escape(m.name) + "Display\" color=\"" + triple(m.colour) + "\" opacity=\"" + opacity +
             "\" visibility=\"true\" backfaceCulling=\"" + (m.opacity < 1 ? "false" : "true") +
             "\" sliceIntersectionVisibility=\"true\" scalarVisibility=\"" + (m.vertex_colours ? "true" : "false") +
             "\"" + (m.vertex_colours ? " activeScalarName=\"RGBA\" scalarRangeFlag=\"UseDirectMapping\"" : ""));
    node("Model", id,
         "name=\"" + markup_escape(m.name) + "\" storageNodeRef=\"" + s + "\" displayNodeRef=\"" + d +
             "\" references=\"display:" + d + ";storage:" + s + ";\"");
  }
  for (const auto& mk : markups) {
    ++n;
    const std::string s = "vtkMRMLMarkupsJsonStorageNode" + std::to_string(n),
                      d = "vtkMRMLMarkupsDisplayNode" + std::to_string(n),
                      id = (mk.curve ? "vtkMRMLMarkupsCurveNode" : "vtkMRMLMarkupsFiducialNode") + std::to_string(n);
    node("MarkupsJsonStorage", s,
         "name=\"" + markup_escape(mk.name) + "Storage\" fileName=\"" + markup_escape(mk.file) + "\"");
    node("MarkupsDisplay", d,
         "name=\"" + markup_escape(mk.name) + "Display\" color=\"" + triple(mk.colour) + "\" selectedColor=\"" +
             triple(mk.colour) + "\" visibility=\"true\"");
    node(mk.curve ? "MarkupsCurve" : "MarkupsFiducial", id,
         "name=\"" + markup_escape(mk.name) + "\" storageNodeRef=\"" + s + "\" displayNodeRef=\"" + d +
             "\" references=\"display:" + d + ";storage:" + s + ";\"");
  }
  x += "</MRML>\n";
  return x;
}

}  // namespace lungplan::exporter
