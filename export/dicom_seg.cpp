// DICOM SEG through DCMTK's dcmseg (export/dicom_seg.hpp).
#include "export/dicom_seg.hpp"

#include <cmath>
#include <cstdio>
#include <memory>

#include <dcmtk/config/osconfig.h>  // first, as DCMTK requires
#include <dcmtk/dcmdata/dcdeftag.h>
#include <dcmtk/dcmdata/dcfilefo.h>
#include <dcmtk/dcmdata/dcuid.h>
#include <dcmtk/dcmfg/fgderimg.h>
#include <dcmtk/dcmfg/fgfracon.h>
#include <dcmtk/dcmfg/fgpixmsr.h>
#include <dcmtk/dcmfg/fgplanor.h>
#include <dcmtk/dcmfg/fgplanpo.h>
#include <dcmtk/dcmiod/cielabutil.h>
#include <dcmtk/dcmiod/iodreferences.h>
#include <dcmtk/dcmiod/iodutil.h>
#include <dcmtk/dcmseg/segdoc.h>
#include <dcmtk/dcmseg/segment.h>
#include <dcmtk/oflog/oflog.h>

#include "core/error.hpp"
#include "core/fs.hpp"

namespace lungplan::dicomseg {

namespace stdfs = std::filesystem;

Code codes::lung_region(const std::string& name) {
  static const std::pair<const char*, Code> lobes[] = {{"RUL", {"45653009", "SCT", "Upper lobe of right lung"}},
                                                       {"RML", {"72481006", "SCT", "Middle lobe of right lung"}},
                                                       {"RLL", {"266005", "SCT", "Lower lobe of right lung"}},
                                                       {"LUL", {"44714003", "SCT", "Upper lobe of left lung"}},
                                                       {"LLL", {"90572001", "SCT", "Lower lobe of left lung"}}};
  for (const auto& [lobe, code] : lobes)
    if (name == lobe) return code;
  const bool right = name.rfind("R", 0) == 0 || name.find("right") != std::string::npos;
  const bool left = name.rfind("L", 0) == 0 || name.find("left") != std::string::npos;
  if (right && !left) return right_lung;
  if (left && !right) return left_lung;
  return lung;
}

std::string misfit(const io::DicomSeries& series, const Grid& g) {
  if (std::size_t(g.size[2]) != series.files.size())
    return "the masks have " + std::to_string(g.size[2]) + " slices and the series " +
           std::to_string(series.files.size()) + " (the CT was resampled: input.dicom_resample)";
  const Vec3 normal = g.direction.col(2);
  for (std::int64_t k = 0; k < g.size[2]; ++k) {
    const double off = g.to_world(0, 0, k).dot(normal) - series.positions[std::size_t(k)];
    if (std::abs(off) > 0.01 + 0.01 * series.step_mm)
      return "the masks' slice " + std::to_string(k) + " lies " + message_number(off) + " mm from the series' file " +
             series.files[std::size_t(k)];
  }
  if (g.size[0] > 65535 || g.size[1] > 65535) return "its slices are over 65535 pixels across";
  return "";
}

namespace {

void check(const OFCondition& c, const std::string& what) {
  if (c.bad()) throw_internal("DICOM SEG: " + what + ": " + std::string(c.text()));
}

std::string decimal(double v) {
  char s[32];
  std::snprintf(s, sizeof s, "%.6g", std::abs(v) < 1e-9 ? 0.0 : v);  // DS: at most 16 characters
  return s;
}

CodeSequenceMacro code(const Code& c) {
  return CodeSequenceMacro(c.value.c_str(), c.scheme.c_str(), c.meaning.c_str());
}

std::unique_ptr<DcmSegmentation> create(const Grid& g, const std::string& version) {
  IODGeneralEquipmentModule::EquipmentInfo equipment("lungplan", "lungplan", "0", version.c_str());
  ContentIdentificationMacro ident("1", "LUNGPLAN", "lungs, airways, vessels and nodules for planning", "");
  DcmSegmentation* raw = nullptr;
  check(DcmSegmentation::createBinarySegmentation(raw, Uint16(g.size[1]), Uint16(g.size[0]), equipment, ident),
        "creating the object");
  return std::unique_ptr<DcmSegmentation>(raw);
}

// The patient, study and frame of reference of the source series (its first file), and its SOP class.
std::string import_source(DcmSegmentation& seg, const io::DicomSeries& series) {
  DcmFileFormat file;
  // Headers only: pixel data (JPEG Lossless in the RICORD series) is neither read nor decoded.
  if (file.loadFile(series.files.front().c_str(), EXS_Unknown, EGL_noChange, 4096).bad())
    throw_input("DICOM SEG: cannot read the source file '" + series.files.front() + "'");
  check(seg.importFromSourceImage(*file.getDataset(), OFTrue), "taking patient, study and frame of reference");
  OFString sop_class;
  file.getDataset()->findAndGetOFString(DCM_SOPClassUID, sop_class);
  seg.getSeries().setSeriesDescription("lungplan segmentation");
  seg.getSeries().setSeriesNumber("900");
  return sop_class.empty() ? std::string(UID_CTImageStorage) : std::string(sop_class.c_str());
}

void shared_groups(DcmSegmentation& seg, const Grid& g) {
  const Vec3 r = g.direction.col(0), c = g.direction.col(1);
  std::unique_ptr<FGPlaneOrientationPatient> orient(
      FGPlaneOrientationPatient::createMinimal(decimal(r.x()).c_str(), decimal(r.y()).c_str(), decimal(r.z()).c_str(),
                                               decimal(c.x()).c_str(), decimal(c.y()).c_str(), decimal(c.z()).c_str()));
  check(seg.addForAllFrames(*orient), "plane orientation");
  FGPixelMeasures measures;
  // Pixel Spacing is row spacing (between rows: y) then column spacing (x).
  check(measures.setPixelSpacing((decimal(g.spacing.y()) + "\\" + decimal(g.spacing.x())).c_str()), "pixel spacing");
  check(measures.setSliceThickness(decimal(g.spacing.z()).c_str()), "slice thickness");
  check(measures.setSpacingBetweenSlices(decimal(g.spacing.z()).c_str()), "spacing between slices");
  check(seg.addForAllFrames(measures), "pixel measures");
  char uid[100];
  dcmGenerateUniqueIdentifier(uid, SITE_INSTANCE_UID_ROOT);
  check(seg.getDimensions().addDimensionIndex(DCM_ReferencedSegmentNumber, uid, DCM_SegmentIdentificationSequence,
                                              "ReferencedSegmentNumber"),
        "segment dimension");
  check(seg.getDimensions().addDimensionIndex(DCM_ImagePositionPatient, uid, DCM_PlanePositionSequence,
                                              "ImagePositionPatient"),
        "position dimension");
}

Uint16 add_segment(DcmSegmentation& seg, const Segment& s) {
  DcmSegment* segment = nullptr;
  check(DcmSegment::create(segment, s.label.substr(0, 64).c_str(), code(s.category), code(s.type),
                           DcmSegTypes::SAT_AUTOMATIC, "lungplan"),
        "segment '" + s.label + "'");
  std::unique_ptr<DcmSegment> owned(segment);
  if (!s.description.empty()) check(segment->setSegmentDescription(s.description.c_str()), "segment description");
  if (s.region) segment->getGeneralAnatomyCode().getAnatomicRegion() = code(*s.region);
  double L, a, b;
  IODCIELabUtil::rgb2DicomLab(L, a, b, s.colour[0], s.colour[1], s.colour[2]);
  check(
      segment->setRecommendedDisplayCIELabValue(Uint16(std::lround(L)), Uint16(std::lround(a)), Uint16(std::lround(b))),
      "segment colour");
  Uint16 number = 0;
  check(seg.addSegment(segment, number), "adding segment '" + s.label + "'");
  (void)owned.release();  // the document owns it now
  return number;
}

// The per-frame groups of slice k of segment `number`: its position, dimension indices and source slice.
OFVector<FGBase*> frame_groups(const Grid& g, std::int64_t k, Uint16 number, const io::DicomSeries& series,
                               const std::string& sop_class) {
  const Vec3 p = g.to_world(0, 0, k);
  OFVector<FGBase*> groups;
  groups.push_back(
      FGPlanePosPatient::createMinimal(decimal(p.x()).c_str(), decimal(p.y()).c_str(), decimal(p.z()).c_str()));
  auto* content = new FGFrameContent();
  content->setDimensionIndexValues(number, 0);
  content->setDimensionIndexValues(Uint32(k + 1), 1);
  groups.push_back(content);
  auto* derivation = new FGDerivationImage();
  DerivationImageItem* item = nullptr;
  check(derivation->addDerivationImageItem(CodeSequenceMacro("113076", "DCM", "Segmentation"), "", item),
        "derivation image");
  auto* source = new SourceImageItem();
  source->getPurposeOfReferenceCode().set("121322", "DCM", "Source image for image processing operation");
  source->getImageSOPInstanceReference().setReferencedSOPClassUID(sop_class.c_str());
  source->getImageSOPInstanceReference().setReferencedSOPInstanceUID(series.sop_instances[std::size_t(k)].c_str());
  item->getSourceImageItems().push_back(source);
  groups.push_back(derivation);
  return groups;
}

}  // namespace

Written write(const stdfs::path& path, const io::DicomSeries& series, const Grid& g,
              const std::vector<Segment>& segments, const std::string& software_version) {
  if (const std::string m = misfit(series, g); !m.empty()) throw_input("DICOM SEG: " + m);
  // DCMTK's own warnings (a dimension check it skips while frames are added) are not the user's.
  OFLog::configure(OFLogger::ERROR_LOG_LEVEL);
  auto seg = create(g, software_version);
  const std::string sop_class = import_source(*seg, series);
  shared_groups(*seg, g);
  Written w;
  const std::size_t plane = std::size_t(g.size[0] * g.size[1]);
  std::vector<Uint8> frame(plane);
  IODReferences references;
  std::vector<bool> referenced(series.files.size(), false);
  for (const auto& s : segments) {
    const Uint16 number = add_segment(*seg, s);
    ++w.segments;
    for (std::int64_t k = 0; k < g.size[2]; ++k) {
      const std::uint8_t* slice = s.mask->data.data() + std::size_t(k) * plane;
      bool any = false;
      for (std::size_t i = 0; i < plane; ++i) {
        frame[i] = (s.value == 0 ? slice[i] != 0 : slice[i] == s.value) ? 1 : 0;
        any = any || frame[i];
      }
      if (!any) continue;
      OFVector<FGBase*> groups = frame_groups(g, k, number, series, sop_class);
      const OFCondition added = seg->addFrame(frame.data(), number, groups);
      DcmIODUtil::freeContainer(groups);
      check(added, "adding a frame of '" + s.label + "'");
      ++w.frames;
      if (!referenced[std::size_t(k)]) {
        referenced[std::size_t(k)] = true;
        OFString patient, study;
        seg->getPatient().getPatientID(patient);
        seg->getStudy().getStudyInstanceUID(study);
        references.add(new IODImageReference(patient, study, series.uid.c_str(),
                                             series.sop_instances[std::size_t(k)].c_str(), sop_class.c_str()));
      }
    }
  }
  if (w.frames == 0) throw_input("DICOM SEG: every segment is empty");
  seg->getCommonInstanceReference().addReferences(references);
  fs::AtomicFile out(path);
  check(seg->saveFile(out.path().c_str(), EXS_LittleEndianExplicit), "writing '" + path.string() + "'");
  out.commit();
  return w;
}

}  // namespace lungplan::dicomseg
