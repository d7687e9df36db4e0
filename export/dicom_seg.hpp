#pragma once
// DICOM SEG, what a hospital's archive takes for segmentations: the workspace's masks as the
// segments of one binary Segmentation object (DCMTK's dcmseg) that refers to the CT series it was
// made from (its patient, study and frame of reference, and per frame the source slice's SOP
// instance). DCMTK's headers stay in dicom_seg.cpp.
#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/dicom.hpp"
#include "core/volume.hpp"

namespace lungplan::dicomseg {

// A coded concept (SCT: SNOMED CT, DCM: DICOM's own).
struct Code {
  std::string value, scheme, meaning;
};

// One segment: the voxels of `mask` equal to `value` (any nonzero value when value is 0).
struct Segment {
  std::string label;  // at most 64 characters
  std::string description;
  Code category, type;
  std::optional<Code> region;  // anatomic region, where the type alone does not place it
  const Mask* mask = nullptr;
  int value = 0;
  std::array<float, 3> colour{1, 1, 1};  // RGB in [0, 1], written as the recommended CIELab
};

// The codes lungplan uses (docs/export.md lists them).
namespace codes {
inline const Code anatomical_structure{"123037004", "SCT", "Anatomical Structure"};
inline const Code altered_structure{"49755003", "SCT", "Morphologically Altered Structure"};
inline const Code bronchus{"955009", "SCT", "Bronchus"};
inline const Code blood_vessel{"59820001", "SCT", "Blood vessel"};
inline const Code lung{"39607008", "SCT", "Lung"};
inline const Code right_lung{"3341006", "SCT", "Right lung"};
inline const Code left_lung{"44029006", "SCT", "Left lung"};
inline const Code nodule{"27925004", "SCT", "Nodule"};
// A lung or lobe by lungplan's name for it (RUL, ..., "right lung", "RML+RLL"): the lobe's own
// code, or the lung of its side for a lung or lobes taken together, or Lung.
Code lung_region(const std::string& name);
}  // namespace codes

struct Written {
  std::size_t segments = 0, frames = 0;
};

// Why the masks on `grid` cannot be a SEG of the series ("" when they can): they must lie on the
// series' own grid, one slice per file at its position (not a CT resampled onto even steps).
std::string misfit(const io::DicomSeries& series, const Grid& grid);

// Writes the SEG to `path` (atomically): one frame per slice of the grid that holds voxels of a
// segment. An input error when misfit() names a reason, or a source file DCMTK cannot read.
Written write(const std::filesystem::path& path, const io::DicomSeries& series, const Grid& grid,
              const std::vector<Segment>& segments, const std::string& software_version);

}  // namespace lungplan::dicomseg
