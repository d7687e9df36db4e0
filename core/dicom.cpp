// DICOM folders through DCMTK, headers and voxels (this file is the only one here that reads
// DICOM; export/dicom_seg.cpp writes it). DCMTK parses every file whole and refuses a data
// element whose length runs past the end of the file. GDCM, which ITK reads DICOM through, was
// dropped for both: it allocated the length a data element declares before reading it (a 2 kB
// file declaring 300 MB cost 300 MB), and Debian builds it with assertions that abort the process
// on a malformed file meta group or a SamplesPerPixel above 4 (both found by fuzz/fuzz_dicom.cpp).
#include "core/dicom.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <mutex>
#include <set>
#include <sstream>

#include <Eigen/Dense>
#include <dcmtk/config/osconfig.h>
#include <dcmtk/dcmdata/dcdeftag.h>
#include <dcmtk/dcmdata/dcfilefo.h>
#include <dcmtk/dcmdata/dcmetinf.h>
#include <dcmtk/dcmdata/dcrledrg.h>
#include <dcmtk/dcmdata/dcxfer.h>
#include <dcmtk/dcmjpeg/djdecode.h>
#include <dcmtk/dcmjpls/djdecode.h>
#include <dcmtk/oflog/oflog.h>

#include "core/error.hpp"

namespace lungplan::io {

namespace stdfs = std::filesystem;

namespace {

// The tags read from every file (headers only).
const DcmTagKey kMediaStorage = DCM_MediaStorageSOPClassUID, kSopClass = DCM_SOPClassUID,
                kSopInstance = DCM_SOPInstanceUID, kImageType = DCM_ImageType, kModality = DCM_Modality,
                kDescription = DCM_SeriesDescription, kThickness = DCM_SliceThickness, kKernel = DCM_ConvolutionKernel,
                kTilt = DCM_GantryDetectorTilt, kSeriesUid = DCM_SeriesInstanceUID,
                kPosition = DCM_ImagePositionPatient, kOrientation = DCM_ImageOrientationPatient,
                kFrameOfReference = DCM_FrameOfReferenceUID, kPixelSpacing = DCM_PixelSpacing;
// Values longer than this are left in the file while the header is parsed (the pixels among them).
constexpr Uint32 kMaxHeaderValue = 4096;

constexpr const char* kDicomDirClass = "1.2.840.10008.1.3.10";
constexpr const char* kCtImageClass = "1.2.840.10008.5.1.4.1.1.2";
constexpr const char* kEnhancedCtClass = "1.2.840.10008.5.1.4.1.1.2.1";
// Steps that differ from the median by more than this (and 0.01 mm) are uneven.
constexpr double kStepTolerance = 0.02;
// A series is axial when its normal is within this of the body's long axis; tilted beyond this.
constexpr double kAxialDeg = 30.0, kTiltDeg = 0.05;

// One file's header as DCMTK parsed it: the values of the tags above (every value of a
// multi-valued one, backslash-separated), or why it is no DICOM file.
struct DicomHeader {
  std::string not_dicom;  // empty: a DICOM file
  std::map<DcmTagKey, std::string> values;
  bool pixels = false;  // it holds pixel data
};

DicomHeader read_dicom_header(const std::string& file) {
  // DCMTK's own log lines about a broken file: lungplan says what it skipped, and why.
  static const bool quiet = [] {
    OFLog::getLogger("dcmtk.dcmdata").setLogLevel(OFLogger::OFF_LOG_LEVEL);
    return true;
  }();
  (void)quiet;
  DicomHeader h;
  DcmFileFormat ff;
  const OFCondition c = ff.loadFile(file.c_str(), EXS_Unknown, EGL_noChange, kMaxHeaderValue, ERM_autoDetect);
  if (c.bad()) {
    h.not_dicom = std::string("its data elements do not parse (DCMTK: ") + c.text() + ")";
    return h;
  }
  DcmDataset* ds = ff.getDataset();
  DcmMetaInfo* meta = ff.getMetaInfo();
  for (const DcmTagKey& t : {kMediaStorage, kSopClass, kSopInstance, kImageType, kModality, kDescription, kThickness,
                             kKernel, kTilt, kSeriesUid, kPosition, kOrientation, kFrameOfReference, kPixelSpacing}) {
    OFString v;
    DcmItem* from = t.getGroup() == 0x0002 ? static_cast<DcmItem*>(meta) : static_cast<DcmItem*>(ds);
    if (from && from->findAndGetOFStringArray(t, v).good()) h.values[t] = v.c_str();
  }
  h.pixels = ds && ds->tagExists(DCM_PixelData);
  // A file without the DICOM preamble that names no SOP class is bytes DCMTK could read as a
  // dataset (a text file can be), not a DICOM file.
  if (!h.values.count(kSopClass) && !h.values.count(kMediaStorage)) h.not_dicom = "not a DICOM file";
  return h;
}

std::string trimmed(const char* v) {
  std::string s = v ? v : "";
  while (!s.empty() && (s.back() == ' ' || s.back() == '\0')) s.pop_back();
  std::size_t i = 0;
  while (i < s.size() && s[i] == ' ') ++i;
  return s.substr(i);
}

// A DICOM multi-valued decimal string ("1\0\0\0\1\0") as numbers; empty when malformed.
std::vector<double> numbers(const std::string& s) {
  std::vector<double> out;
  std::stringstream in(s);
  for (std::string item; std::getline(in, item, '\\');) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (end == item.c_str() || !std::isfinite(v)) return {};
    out.push_back(v);
  }
  return out;
}

std::string mm(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", v);
  return buf;
}

std::string name_of(const stdfs::path& folder, const std::string& file) {
  return stdfs::path(file).lexically_relative(folder).generic_string();
}

// One image file of a series, as its header says.
struct Slice {
  std::string file, sop;
  Eigen::Vector3d position, row, col;
};

// The series' slices sorted along their normal, with its steps and orientation checked.
void order_and_check(DicomSeries& s, std::vector<Slice>& slices, const stdfs::path& folder) {
  const Eigen::Vector3d normal = slices.front().row.cross(slices.front().col).normalized();
  for (const auto& sl : slices)
    if ((sl.row - slices.front().row).norm() > 1e-3 || (sl.col - slices.front().col).norm() > 1e-3) {
      s.problem = "its slices have different orientations (" + name_of(folder, sl.file) + ")";
      break;
    }
  std::sort(slices.begin(), slices.end(),
            [&](const Slice& a, const Slice& b) { return a.position.dot(normal) < b.position.dot(normal); });
  for (const auto& sl : slices) {
    s.files.push_back(sl.file);
    s.sop_instances.push_back(sl.sop);
    s.positions.push_back(sl.position.dot(normal));
  }
  s.axial = std::abs(normal.z()) >= std::cos(kAxialDeg * M_PI / 180.0);
  if (slices.size() < 2) {
    if (s.problem.empty()) s.problem = "it has one slice, not a volume";
    return;
  }
  std::vector<double> steps;
  for (std::size_t i = 1; i < s.positions.size(); ++i) steps.push_back(s.positions[i] - s.positions[i - 1]);
  std::vector<double> sorted = steps;
  std::nth_element(sorted.begin(), sorted.begin() + std::ptrdiff_t(sorted.size() / 2), sorted.end());
  s.step_mm = sorted[sorted.size() / 2];
  const Eigen::Vector3d through = slices.back().position - slices.front().position;
  if (through.norm() > 1e-6)
    s.tilt_deg = std::acos(std::clamp(std::abs(through.normalized().dot(normal)), 0.0, 1.0)) * 180.0 / M_PI;
  if (!s.problem.empty()) return;
  if (s.tilt_deg > kTiltDeg) {
    s.problem = "its slices are sheared by a gantry tilt of " + mm(s.tilt_deg) +
                " deg (lungplan does not resample tilted series: reconstruct it without tilt, or choose another)";
    return;
  }
  if (s.step_mm < 1e-3) {
    s.problem = "several of its slices lie at one position (" + name_of(folder, s.files[1]) + ")";
    return;
  }
  const double tol = std::max(0.01, kStepTolerance * s.step_mm);
  for (std::size_t i = 0; i < steps.size(); ++i) {
    if (std::abs(steps[i] - s.step_mm) <= tol) continue;
    if (steps[i] < 1e-3) {
      s.problem = "two of its slices lie at one position (" + name_of(folder, s.files[i]) + " and " +
                  name_of(folder, s.files[i + 1]) + ")";
      return;
    }
    const double ratio = steps[i] / s.step_mm;
    const long missing = std::lround(ratio) - 1;
    const bool whole = missing >= 1 && std::abs(ratio - double(missing + 1)) * s.step_mm <= tol;
    s.problem = (whole ? std::to_string(missing) + " slice(s) missing" : std::string("uneven spacing")) + " between " +
                name_of(folder, s.files[i]) + " (at " + mm(s.positions[i]) + " mm) and " +
                name_of(folder, s.files[i + 1]) + " (at " + mm(s.positions[i + 1]) + " mm): a step of " + mm(steps[i]) +
                " mm where the series steps " + mm(s.step_mm) + " mm";
    s.resamplable = true;
    return;
  }
}

}  // namespace

json DicomSeries::to_json() const {
  return {{"series_uid", uid},
          {"description", description},
          {"modality", modality},
          {"kernel", kernel},
          {"image_type", image_type},
          {"slices", files.size()},
          {"step_mm", step_mm},
          {"slice_thickness_mm", thickness_mm},
          {"pixel_spacing_mm", pixel_spacing_mm},
          {"axial", axial},
          {"tilt_deg", tilt_deg},
          {"problem", problem}};
}

std::string DicomFolder::table() const {
  std::ostringstream os;
  os << "  series UID | description | modality | slices | step mm | kernel | usable\n";
  for (const auto& s : series)
    os << "  " << s.uid << " | " << (s.description.empty() ? "-" : s.description) << " | " << s.modality << " | "
       << s.files.size() << " | " << mm(s.step_mm) << " | " << (s.kernel.empty() ? "-" : s.kernel) << " | "
       << (s.localizer         ? "no: a localizer (scout)"
           : s.problem.empty() ? "yes"
                               : "no: " + s.problem)
       << "\n";
  if (!skipped.empty())
    os << "  skipped " << skipped.size() << " file(s) that are not CT slices, e.g. " << skipped.front() << "\n";
  return os.str();
}

// Long because it reads every file's header once and sorts each into its series or the skipped
// list, with the reason; the per-series checks are in order_and_check.
DicomFolder scan_dicom_folder(const stdfs::path& folder) {
  std::vector<std::string> files;
  std::error_code ec;
  for (auto it = stdfs::recursive_directory_iterator(folder, ec); !ec && it != stdfs::recursive_directory_iterator();
       it.increment(ec))
    if (it->is_regular_file(ec)) files.push_back(it->path().string());
  if (ec) throw_input("cannot list DICOM folder '" + folder.string() + "': " + ec.message());
  std::sort(files.begin(), files.end());
  DicomFolder out;
  out.folder = folder;
  std::map<std::string, std::vector<Slice>> by_series;
  std::map<std::string, DicomSeries> info;
  std::vector<std::string> uid_order;
  for (const auto& f : files) {
    const std::string name = name_of(folder, f);
    const DicomHeader header = read_dicom_header(f);
    if (!header.not_dicom.empty()) {
      out.skipped.push_back(
          name + ": " +
          (header.not_dicom == "not a DICOM file" ? header.not_dicom : "not a DICOM file: " + header.not_dicom));
      continue;
    }
    const auto value = [&](const DcmTagKey& t) {
      const auto it = header.values.find(t);
      return trimmed(it == header.values.end() ? nullptr : it->second.c_str());
    };
    const std::string sop_class = value(kSopClass).empty() ? value(kMediaStorage) : value(kSopClass);
    if (sop_class == kDicomDirClass || stdfs::path(f).filename() == "DICOMDIR") {
      out.skipped.push_back(name + ": a DICOMDIR (an index of the files, not an image)");
      continue;
    }
    if (sop_class == kEnhancedCtClass) {
      out.skipped.push_back(name + ": an enhanced (multi-frame) CT, which lungplan does not read");
      continue;
    }
    const auto position = numbers(value(kPosition)), orientation = numbers(value(kOrientation));
    if (position.size() != 3 || orientation.size() != 6) {
      out.skipped.push_back(name + ": not an image slice (SOP class " + sop_class + ", modality " + value(kModality) +
                            ": no image position and orientation)");
      continue;
    }
    if (!header.pixels) {
      out.skipped.push_back(name + ": an image slice without pixel data");
      continue;
    }
    const std::string uid = value(kSeriesUid);
    if (!info.count(uid)) {
      uid_order.push_back(uid);
      DicomSeries& s = info[uid];
      s.uid = uid;
      s.description = value(kDescription);
      s.modality = value(kModality);
      s.kernel = value(kKernel);
      s.image_type = value(kImageType);
      s.frame_of_reference = value(kFrameOfReference);
      const auto th = numbers(value(kThickness));
      s.thickness_mm = th.empty() ? 0 : th.front();
      const auto ps = numbers(value(kPixelSpacing));
      s.pixel_spacing_mm = ps.empty() ? 0 : ps.front();
    }
    if (value(kImageType).find("LOCALIZER") != std::string::npos) info[uid].localizer = true;
    if (sop_class != kCtImageClass && info[uid].modality == "CT")
      info[uid].modality = "CT (SOP class " + sop_class + ")";
    by_series[uid].push_back({f, value(kSopInstance), Eigen::Vector3d(position[0], position[1], position[2]),
                              Eigen::Vector3d(orientation[0], orientation[1], orientation[2]).normalized(),
                              Eigen::Vector3d(orientation[3], orientation[4], orientation[5]).normalized()});
  }
  for (const auto& uid : uid_order) {
    DicomSeries s = info[uid];
    order_and_check(s, by_series[uid], folder);
    out.series.push_back(std::move(s));
  }
  if (out.series.empty())
    throw_input("folder '" + folder.string() + "' holds no DICOM series" +
                (out.skipped.empty() ? " (no files)"
                                     : " (" + std::to_string(out.skipped.size()) +
                                           " file(s), none a slice: " + out.skipped.front() + ")"));
  return out;
}

namespace {

bool is_ct(const DicomSeries& s) { return s.modality == "CT"; }

}  // namespace

// Long because each way a choice can fail has its own message, naming what to do.
DicomChoice choose_series(const DicomFolder& f, const std::optional<std::string>& wanted, bool resample) {
  const std::string where = "DICOM folder '" + f.folder.string() + "'";
  const auto usable = [&](const DicomSeries& s) { return s.problem.empty() || (resample && s.resamplable); };
  const auto refuse = [&](const std::string& why) -> DicomChoice {
    throw_input(where + ": " + why + "\n" + f.table());
  };
  DicomChoice c;
  if (wanted) {
    std::vector<std::size_t> hits;
    for (std::size_t i = 0; i < f.series.size(); ++i)
      if (f.series[i].uid == *wanted || f.series[i].description == *wanted) hits.push_back(i);
    if (hits.empty()) return refuse("no series has the UID or description '" + *wanted + "' (input.series)");
    if (hits.size() > 1)
      return refuse(std::to_string(hits.size()) + " series are described '" + *wanted +
                    "': give input.series as one of their UIDs");
    c.index = hits.front();
    const DicomSeries& s = f.series[c.index];
    if (!usable(s))
      return refuse("series '" + *wanted + "' cannot be read as a volume: " + s.problem +
                    (s.resamplable ? " (input.dicom_resample: true resamples it onto even steps)" : ""));
    c.why = "named by input.series";
  } else {
    std::vector<std::size_t> ok;
    for (std::size_t i = 0; i < f.series.size(); ++i)
      if (is_ct(f.series[i]) && f.series[i].axial && !f.series[i].localizer && usable(f.series[i])) ok.push_back(i);
    if (ok.empty()) {
      const bool any_ct = std::any_of(f.series.begin(), f.series.end(), is_ct);
      if (!any_ct) return refuse("no series in it is a CT");
      for (const auto& s : f.series)
        if (is_ct(s) && s.axial && !s.localizer && !s.problem.empty())
          return refuse("its CT series '" + (s.description.empty() ? s.uid : s.description) +
                        "' cannot be read as a volume: " + s.problem +
                        (s.resamplable ? " (input.dicom_resample: true resamples it onto even steps)" : ""));
      return refuse("no axial CT series in it (only localizers or other orientations): give input.series");
    }
    std::sort(ok.begin(), ok.end(), [&](std::size_t a, std::size_t b) {
      return f.series[a].step_mm < f.series[b].step_mm ||
             (f.series[a].step_mm == f.series[b].step_mm && f.series[a].files.size() > f.series[b].files.size());
    });
    if (ok.size() > 1 && f.series[ok[1]].step_mm - f.series[ok[0]].step_mm <= 0.01 * f.series[ok[0]].step_mm)
      return refuse("several axial CT series are equally thin (" + mm(f.series[ok[0]].step_mm) +
                    " mm): give input.series as the UID or description of the one to plan on");
    c.index = ok.front();
    c.why = "the thinnest complete axial CT series (" + mm(f.series[c.index].step_mm) + " mm between slices)";
    if (ok.size() > 1) c.why += "; the next is " + mm(f.series[ok[1]].step_mm) + " mm";
  }
  c.resample = !f.series[c.index].problem.empty();
  if (c.resample) c.why += "; resampled onto even steps (input.dicom_resample): " + f.series[c.index].problem;
  return c;
}

namespace {

// Larger slices than this are refused before their pixels are decoded (CT slices are 512 or 1024
// pixels a side).
constexpr Uint16 kMaxSliceSide = 4096;
constexpr double kMaxSeriesVoxels = 2e9;  // as for any volume (core/io.cpp)

void register_decoders() {
  static std::once_flag once;
  std::call_once(once, [] {
    DJDecoderRegistration::registerCodecs();
    DJLSDecoderRegistration::registerCodecs();
    DcmRLEDecoderRegistration::registerCodecs();
  });
}

// The pixel format one slice declares.
struct PixelFormat {
  Uint16 rows = 0, columns = 0, samples = 1, allocated = 0, stored = 0, high_bit = 0, representation = 0;
  Float64 slope = 1, intercept = 0;
  std::string photometric;
};

PixelFormat pixel_format(DcmDataset& ds, const std::string& file) {
  PixelFormat f;
  const auto need = [&](const DcmTagKey& tag, Uint16& v, const char* name) {
    if (ds.findAndGetUint16(tag, v).bad()) throw_input("DICOM file '" + file + "': it has no " + name);
  };
  need(DCM_Rows, f.rows, "Rows (0028,0010)");
  need(DCM_Columns, f.columns, "Columns (0028,0011)");
  need(DCM_BitsAllocated, f.allocated, "BitsAllocated (0028,0100)");
  need(DCM_PixelRepresentation, f.representation, "PixelRepresentation (0028,0103)");
  if (ds.findAndGetUint16(DCM_SamplesPerPixel, f.samples).bad()) f.samples = 1;
  if (ds.findAndGetUint16(DCM_BitsStored, f.stored).bad()) f.stored = f.allocated;
  if (ds.findAndGetUint16(DCM_HighBit, f.high_bit).bad()) f.high_bit = Uint16(f.stored - 1);
  OFString photometric;
  if (ds.findAndGetOFString(DCM_PhotometricInterpretation, photometric).good())
    f.photometric = trimmed(photometric.c_str());
  if (ds.findAndGetFloat64(DCM_RescaleSlope, f.slope).bad()) f.slope = 1;
  if (ds.findAndGetFloat64(DCM_RescaleIntercept, f.intercept).bad()) f.intercept = 0;
  Sint32 frames = 1;
  if (ds.findAndGetSint32(DCM_NumberOfFrames, frames).bad()) frames = 1;
  const std::string where = "DICOM file '" + file + "': ";
  if (f.samples != 1 || (!f.photometric.empty() && f.photometric != "MONOCHROME2" && f.photometric != "MONOCHROME1"))
    throw_input(where + "its pixels are " + std::to_string(f.samples) + " sample(s) of " +
                (f.photometric.empty() ? std::string("no stated kind") : f.photometric) +
                "; a CT slice is one grey sample per pixel (MONOCHROME2)");
  if (frames != 1) throw_input(where + "it holds " + std::to_string(frames) + " frames; a CT slice holds one");
  if (f.allocated != 8 && f.allocated != 16)
    throw_input(where + "BitsAllocated is " + std::to_string(f.allocated) + "; lungplan reads 8 or 16");
  if (f.stored < 1 || f.stored > f.allocated || f.high_bit >= f.allocated || f.high_bit + 1 < f.stored)
    throw_input(where + "BitsStored " + std::to_string(f.stored) + " and HighBit " + std::to_string(f.high_bit) +
                " do not fit in BitsAllocated " + std::to_string(f.allocated));
  if (f.rows < 1 || f.columns < 1 || f.rows > kMaxSliceSide || f.columns > kMaxSliceSide)
    throw_input(where + "it is " + std::to_string(f.rows) + " x " + std::to_string(f.columns) +
                " pixels; lungplan reads slices of 1 to " + std::to_string(kMaxSliceSide) + " a side");
  if (!std::isfinite(f.slope) || !std::isfinite(f.intercept) || f.slope == 0)
    throw_input(where + "its rescale slope " + std::to_string(f.slope) + " and intercept " +
                std::to_string(f.intercept) + " do not map stored values to HU");
  return f;
}

// A stored value as the format says: the BitsStored bits ending at HighBit, two's complement when
// PixelRepresentation is 1.
double stored_value(std::uint32_t raw, const PixelFormat& f) {
  const std::uint32_t mask = f.stored >= 32 ? 0xffffffffu : (1u << f.stored) - 1u;
  const std::uint32_t v = (raw >> (f.high_bit + 1 - f.stored)) & mask;
  if (f.representation == 1 && (v & (1u << (f.stored - 1))) != 0)
    return double(std::int64_t(v) - (std::int64_t(1) << f.stored));
  return double(v);
}

std::int16_t hu_of(double v) { return std::int16_t(std::clamp(std::round(v), -32768.0, 32767.0)); }

// One slice's pixels as HU into dst (rows x columns of the first slice).
void read_slice(const std::string& file, Uint16 rows, Uint16 columns, std::int16_t* dst) {
  DcmFileFormat ff;
  const OFCondition c = ff.loadFile(file.c_str());
  if (c.bad()) throw_input("DICOM file '" + file + "': its data elements do not parse (DCMTK: " + c.text() + ")");
  DcmDataset& ds = *ff.getDataset();
  const PixelFormat f = pixel_format(ds, file);
  if (f.rows != rows || f.columns != columns)
    throw_input("DICOM file '" + file + "': it is " + std::to_string(f.rows) + " x " + std::to_string(f.columns) +
                " pixels where the series' first slice is " + std::to_string(rows) + " x " + std::to_string(columns));
  const DcmXfer xfer(ds.getOriginalXfer());
  if (ds.chooseRepresentation(EXS_LittleEndianExplicit, nullptr).bad() || !ds.canWriteXfer(EXS_LittleEndianExplicit))
    throw_input("DICOM file '" + file + "': its pixel data (transfer syntax " + xfer.getXferName() +
                ") cannot be decoded");
  const std::size_t count = std::size_t(f.rows) * f.columns;
  unsigned long have = 0;
  if (f.allocated == 16) {
    const Uint16* px = nullptr;
    if (ds.findAndGetUint16Array(DCM_PixelData, px, &have).bad() || !px || have < count)
      throw_input("DICOM file '" + file + "': its pixel data holds " + std::to_string(have) + " of the " +
                  std::to_string(count) + " 16-bit values its size needs");
    for (std::size_t n = 0; n < count; ++n) dst[n] = hu_of(f.slope * stored_value(px[n], f) + f.intercept);
  } else {
    const Uint8* px = nullptr;
    if (ds.findAndGetUint8Array(DCM_PixelData, px, &have).bad() || !px || have < count)
      throw_input("DICOM file '" + file + "': its pixel data holds " + std::to_string(have) + " of the " +
                  std::to_string(count) + " 8-bit values its size needs");
    for (std::size_t n = 0; n < count; ++n) dst[n] = hu_of(f.slope * stored_value(px[n], f) + f.intercept);
  }
}

}  // namespace

Grid read_dicom_series(const DicomSeries& series, std::vector<std::int16_t>& hu) {
  if (series.files.empty()) throw_internal("read_dicom_series: a series without files");
  register_decoders();
  // The first slice's header, read once: its geometry (the scan checked that every slice shares it)
  // and its pixel format, which sizes the volume (the rest must match it).
  DcmFileFormat probe;
  if (probe.loadFile(series.files.front().c_str(), EXS_Unknown, EGL_noChange, kMaxHeaderValue).bad())
    throw_input("DICOM file '" + series.files.front() + "': its data elements do not parse");
  DcmDataset& first = *probe.getDataset();
  const auto value = [&](const DcmTagKey& t) {
    OFString v;
    return first.findAndGetOFStringArray(t, v).good() ? trimmed(v.c_str()) : std::string();
  };
  const auto position = numbers(value(kPosition)), orientation = numbers(value(kOrientation)),
             spacing = numbers(value(kPixelSpacing));
  if (position.size() != 3 || orientation.size() != 6)
    throw_input("DICOM file '" + series.files.front() + "': no image position and orientation");
  if (spacing.size() != 2)
    throw_input("DICOM file '" + series.files.front() + "': PixelSpacing (0028,0030) is not two numbers");
  const Eigen::Vector3d row = Eigen::Vector3d(orientation[0], orientation[1], orientation[2]).normalized(),
                        col = Eigen::Vector3d(orientation[3], orientation[4], orientation[5]).normalized();
  const PixelFormat f = pixel_format(first, series.files.front());
  Grid g;
  g.size = {std::int64_t(f.columns), std::int64_t(f.rows), std::int64_t(series.files.size())};
  // PixelSpacing is (between rows, between columns): the step along a row (i) is its second value.
  g.spacing = Eigen::Vector3d(spacing[1], spacing[0], series.files.size() > 1 ? series.step_mm : 1.0);
  g.origin = Eigen::Vector3d(position[0], position[1], position[2]);
  g.direction.col(0) = row;
  g.direction.col(1) = col;
  g.direction.col(2) = row.cross(col).normalized();
  const std::size_t plane = std::size_t(f.rows) * f.columns;
  if (double(plane) * double(series.files.size()) > kMaxSeriesVoxels)
    throw_input("DICOM series '" + series.uid + "': " + std::to_string(series.files.size()) + " slices of " +
                std::to_string(f.rows) + " x " + std::to_string(f.columns) + " pixels, more than lungplan reads");
  hu.assign(plane * series.files.size(), 0);
  for (std::size_t k = 0; k < series.files.size(); ++k)
    read_slice(series.files[k], f.rows, f.columns, hu.data() + k * plane);
  return g;
}

}  // namespace lungplan::io
