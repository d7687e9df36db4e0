#pragma once
// Volume I/O: CT from a DICOM series folder (DCMTK, core/dicom.cpp; JPEG Lossless, JPEG-LS and
// RLE included), NIfTI, NRRD or MetaImage (ITK, kept inside core/itk_bridge.cpp), in Hounsfield
// units; masks and float maps as NIfTI on the CT's grid. Geometry (origin, spacing, direction) is
// in LPS, as DICOM and ITK give it. Every write is atomic (temporary sibling, then rename).
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include "core/json.hpp"
#include "core/provenance.hpp"
#include "core/volume.hpp"

namespace lungplan::io {

struct CtInfo {
  std::string source;              // file or folder read
  std::string format;              // "DICOM", "NIfTI", "NRRD", "MetaImage"
  std::string modality;            // DICOM (0008,0060) when known
  std::string kernel;              // DICOM (0018,1210) when known
  std::string series_description;  // DICOM (0008,103e) when known
  std::string series_uid;
  std::size_t files = 0;  // DICOM files in the series
  // A DICOM folder: every series in it (DicomSeries::to_json), the files skipped and why, which
  // series was read and why, and that series' frame of reference and SOP instances (slice order).
  json series = json::array();
  std::vector<std::string> skipped;
  std::string chosen_why, frame_of_reference, table;
  std::vector<std::string> sop_instances;
};

// How a DICOM folder is read: the series to take (its UID or description; none: the thinnest
// complete axial CT series) and whether a series with a missing slice or uneven steps is
// resampled onto even steps (with a warning in CtInfo::chosen_why) instead of refused.
struct DicomOptions {
  std::optional<std::string> series;
  bool resample = false;
};

// Reads a CT volume as HU (rescale slope/intercept applied, rounded, clamped to int16).
CtVolume read_ct(const std::filesystem::path& path, CtInfo* info = nullptr, const DicomOptions& dicom = {});
// Reads a label or binary mask (values 0..255; other values are an input error).
Mask read_mask(const std::filesystem::path& path);
// Reads a scalar volume as float32.
FloatVolume read_float(const std::filesystem::path& path);
// Reads only the header's geometry.
Grid read_grid(const std::filesystem::path& path);

// Reads a mask and brings it onto `reference`: unchanged when the grids agree, otherwise
// resampled by nearest neighbour through physical (LPS) coordinates. Grids that do not overlap,
// or whose axes differ by more than `max_angle_deg` (beyond a permutation or flip of axes),
// are an input error that says so.
Mask read_mask_on_grid(const std::filesystem::path& path, const Grid& reference, double max_angle_deg = 0.5);
// The same resampling for a mask already in memory.
Mask resample_to_grid(const Mask& mask, const Grid& reference, const std::string& name, double max_angle_deg = 0.5);

// With a provenance, a NIfTI file carries it in a header extension (core/provenance.hpp).
void write(const std::filesystem::path& path, const Mask& volume, const Provenance& provenance = {});
void write(const std::filesystem::path& path, const CtVolume& volume, const Provenance& provenance = {});
void write(const std::filesystem::path& path, const FloatVolume& volume, const Provenance& provenance = {});

// A float volume mapped read-only from an uncompressed float32 NIfTI-1 file (what write() makes of
// a FloatVolume named .nii): its grid from the header, its voxels the page cache's. Nullopt when
// the file is missing, broken (truncated, not NIfTI) or of any other kind.
struct MappedFloatVolume {
  Grid grid;
  const float* data = nullptr;
  std::shared_ptr<const void> owner;  // keeps data mapped
};
std::optional<MappedFloatVolume> map_float(const std::filesystem::path& path);

// The provenance a file carries (JSON, NIfTI, GLB, OBJ, PLY), if any.
std::optional<json> read_provenance(const std::filesystem::path& path);

// Whether a path names a file ITK can read or a folder (for DICOM).
bool is_volume_path(const std::filesystem::path& path);

}  // namespace lungplan::io
