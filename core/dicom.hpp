#pragma once
// DICOM folders as scanners and archives write them: several series in one folder (a scout, thick
// and thin reconstructions, other kernels), objects that are not images (a DICOMDIR, structured
// reports, presentation states), sometimes a missing slice or a gantry tilt. The folder's headers
// are read first (DCMTK, headers only), each series' slices sorted along its normal and their
// steps checked, and one series chosen, saying which and why, before any voxel is read; then the
// chosen series' voxels (DCMTK again, with its JPEG, JPEG-LS and RLE decoders).
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/grid.hpp"
#include "core/json.hpp"

namespace lungplan::io {

struct DicomSeries {
  std::string uid, description, modality, kernel, image_type, frame_of_reference;
  std::vector<std::string> files;          // the slices, sorted along the normal (lowest first)
  std::vector<std::string> sop_instances;  // one per file, in the same order
  std::vector<double> positions;           // each slice's position along the normal (mm)
  double step_mm = 0;                      // the median step between neighbouring slices
  double thickness_mm = 0, pixel_spacing_mm = 0;
  double tilt_deg = 0;  // between the slices' normal and the line through them
  bool axial = false, localizer = false;
  // Why the series is not an evenly stepped volume ("" when it is), and, for a missing slice or an
  // uneven step, what resampling it would mend (the option input.dicom_resample).
  std::string problem;
  bool resamplable = false;
  json to_json() const;
};

struct DicomFolder {
  std::filesystem::path folder;
  std::vector<DicomSeries> series;
  std::vector<std::string> skipped;  // "file: why" for what is not a slice of an image series
  // The series as a text table (UID, description, modality, slices, step, kernel, problem).
  std::string table() const;
};

// Every series in the folder (and its subfolders). An input error when it holds no DICOM file.
DicomFolder scan_dicom_folder(const std::filesystem::path& folder);

struct DicomChoice {
  std::size_t index = 0;  // into DicomFolder::series
  std::string why;
  bool resample = false;  // its steps are uneven or a slice is missing, and resampling was asked for
};

// The series to read: the one `wanted` names (its UID or its description) or, when none is
// named, the thinnest complete axial CT series. Input errors with the table when the choice is
// ambiguous, names nothing, or finds no complete CT series; a missing slice or an uneven step is
// an input error naming the gap unless `resample` allows mending it; a gantry tilt is refused.
DicomChoice choose_series(const DicomFolder& folder, const std::optional<std::string>& wanted, bool resample);

// The series' slices, in its order (lowest first), as HU (each slice's own rescale slope and
// intercept, rounded and clamped to int16) into `hu`, one slice after another. The grid is the one
// the headers give: origin at the first slice's position, axes its row and column directions and
// their normal, spacing its pixel spacing and the series' step. An input error naming the file
// for a slice that does not parse, is not one 16- or 8-bit grey sample per pixel, differs in size
// from the first, or whose pixel data cannot be decoded or is short.
Grid read_dicom_series(const DicomSeries& series, std::vector<std::int16_t>& hu);

}  // namespace lungplan::io
