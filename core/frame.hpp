#pragma once
// The two patient frames coordinates come in. LPS (DICOM's, ITK's, lungplan's own) and RAS
// (NIfTI's and 3D Slicer's) differ in the signs of x and y.
#include <nlohmann/json.hpp>

#include "core/grid.hpp"

namespace lungplan {

enum class Frame { LPS, RAS };
NLOHMANN_JSON_SERIALIZE_ENUM(Frame, {{Frame::LPS, "LPS"}, {Frame::RAS, "RAS"}})

// A point given in `frame`, in LPS.
inline Vec3 to_lps(const Vec3& p, Frame frame) { return frame == Frame::RAS ? Vec3(-p.x(), -p.y(), p.z()) : p; }

}  // namespace lungplan
