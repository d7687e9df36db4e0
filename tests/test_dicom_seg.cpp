// DICOM SEG on the RICORD series: the whole pipeline from the DICOM folder, its SEG validated by
// dciodvfy (dicom3tools), read back through DCMTK and through pydicom (tests/oracles/dicom_seg.py),
// every segment voxel for voxel equal to its NIfTI mask, every frame referring to its source slice.
#include <cstdio>
#include <map>
#include <memory>
#include <sstream>

#include <dcmtk/config/osconfig.h>
#include <dcmtk/dcmdata/dcdeftag.h>
#include <dcmtk/dcmfg/fgderimg.h>
#include <dcmtk/dcmfg/fgplanpo.h>
#include <dcmtk/dcmfg/fgseg.h>
#include <dcmtk/dcmseg/segdoc.h>
#include <dcmtk/dcmseg/segment.h>
#include <dcmtk/dcmseg/segutils.h>
#include <gtest/gtest.h>

#include "core/dicom.hpp"
#include "core/fs.hpp"
#include "core/io.hpp"
#include "core/json.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
namespace stdfs = std::filesystem;

namespace {

std::string output_of(const std::string& cmd, int& status) {
  std::string out;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return out;
  char buf[4096];
  while (std::size_t n = std::fread(buf, 1, sizeof buf, p)) out.append(buf, n);
  status = pclose(p);
  return out;
}

// The expected voxels of a segment, from the workspace's masks by the segment's label.
std::vector<std::uint8_t> expected(const std::string& label, const stdfs::path& seg_dir, const json& lung_names,
                                   const Mask& lungs) {
  std::vector<std::uint8_t> want(lungs.data.size(), 0);
  for (const auto& [value, name] : lung_names.items())
    if (name.get<std::string>() == label) {
      for (std::size_t i = 0; i < want.size(); ++i) want[i] = lungs.data[i] == std::stoi(value);
      return want;
    }
  const std::map<std::string, std::string> files{{"airways", "airways.nii.gz"},
                                                 {"pulmonary vessels", "vessels.nii.gz"}};
  if (files.count(label)) {
    const Mask m = io::read_mask(seg_dir / files.at(label));
    for (std::size_t i = 0; i < want.size(); ++i) want[i] = m.data[i] != 0;
  }
  return want;
}

// The SEG read back through DCMTK: each frame unpacked and placed on the masks' grid by its
// position, checked to name its slice's SOP instance; the volumes by segment number.
std::map<Uint16, std::vector<std::uint8_t>> read_back(DcmSegmentation& seg, const Grid& g,
                                                      const io::DicomSeries& series) {
  const std::size_t plane = std::size_t(g.size[0] * g.size[1]);
  std::map<Uint16, std::vector<std::uint8_t>> read;
  for (std::size_t f = 0; f < seg.getNumberOfFrames(); ++f) {
    auto& fg = seg.getFunctionalGroups();
    auto* pos = dynamic_cast<FGPlanePosPatient*>(fg.get(Uint32(f), DcmFGTypes::EFG_PLANEPOSPATIENT));
    auto* which = dynamic_cast<FGSegmentation*>(fg.get(Uint32(f), DcmFGTypes::EFG_SEGMENTATION));
    auto* derivation = dynamic_cast<FGDerivationImage*>(fg.get(Uint32(f), DcmFGTypes::EFG_DERIVATIONIMAGE));
    EXPECT_TRUE(pos && which && derivation) << "frame " << f;
    if (!pos || !which || !derivation) return {};
    Float64 x = 0, y = 0, z = 0;
    pos->getImagePositionPatient(x, y, z);
    const Vec3 index = g.to_index(Vec3(x, y, z));
    const auto k = std::int64_t(std::llround(index.z()));
    EXPECT_LE(std::abs(index.x()) + std::abs(index.y()) + std::abs(index.z() - double(k)), 0.02) << "frame " << f;
    if (k < 0 || k >= g.size[2]) return {};
    OFString source;
    derivation->getDerivationImageItems()
        .front()
        ->getSourceImageItems()
        .front()
        ->getImageSOPInstanceReference()
        .getReferencedSOPInstanceUID(source);
    EXPECT_EQ(std::string(source.c_str()), series.sop_instances[std::size_t(k)]) << "frame " << f;
    Uint16 number = 0;
    which->getReferencedSegmentNumber(number);
    std::unique_ptr<DcmIODTypes::Frame> unpacked(
        DcmSegUtils::unpackBinaryFrame(seg.getFrame(f), Uint16(g.size[1]), Uint16(g.size[0])));
    if (!unpacked) return {};
    auto& vol = read[number];
    vol.resize(std::size_t(g.voxel_count()), 0);
    std::copy(unpacked->pixData, unpacked->pixData + plane, vol.begin() + std::ptrdiff_t(std::size_t(k) * plane));
  }
  return read;
}

// pydicom, independently of DCMTK (tests/oracles/dicom_seg.py).
void expect_pydicom_agrees(const stdfs::path& file, const stdfs::path& dicom, const stdfs::path& ws) {
  int status = -1;
  const std::string oracle = test::python() + " " + (test::source_dir() / "tests/oracles/dicom_seg.py").string() + " " +
                             file.string() + " " + dicom.string() + " " + ws.string() + " 2>&1";
  const std::string said = output_of(oracle, status);
  EXPECT_EQ(status, 0) << said;
  EXPECT_NE(said.find("\"problems\": []"), std::string::npos) << said;
}

}  // namespace

TEST(DicomSegData, RicordSegValidatesAndReadsBackAsTheMasks) {
  LUNGPLAN_REQUIRE_DATA(dicom, "ricord-chest-ct/dicom");
  test::TempDir dir("dicom-seg");
  const auto cfg = dir / "ricord.yaml";
  // A target in the left lower lobe: the export needs a plan file (found or not).
  test::write_text(cfg, "workspace: ws\ninput:\n  ct: " + dicom.string() +
                            "\nplanner:\n  time_limit: 2\n  first_only: true\ntargets:\n  points: [[-70.77, -35.16, "
                            "-178.0]]\n  frame: RAS\nexport:\n  images: false\n  pages: false\n  stl: false\n"
                            "  ply: false\n");
  const auto r = test::run_tool("lungplan", "run " + cfg.string() + " -q");
  // 4: no plan found in the 2 s, which the SEG does not need; the export runs either way.
  ASSERT_TRUE(r.exit_code == 0 || r.exit_code == 4) << r.exit_code << "\n" << r.err;
  const stdfs::path ws = dir / "ws", file = ws / "meshes/segmentation.seg.dcm";
  ASSERT_TRUE(stdfs::exists(file));
  const json report = read_json_file(ws / "meshes/manifest.json").at("report").at("dicom_seg");
  EXPECT_EQ(report.at("file"), "meshes/segmentation.seg.dcm");

  // dicom3tools' validator: no error.
  int status = -1;
  const std::string verdict = output_of("dciodvfy " + file.string() + " 2>&1", status);
  EXPECT_NE(verdict.find("Segmentation"), std::string::npos) << verdict;
  EXPECT_EQ(verdict.find("Error"), std::string::npos) << verdict;

  // DCMTK: every segment against its mask.
  const io::DicomFolder folder = io::scan_dicom_folder(dicom);
  ASSERT_EQ(folder.series.size(), 1u);
  const io::DicomSeries& series = folder.series.front();
  const Mask lungs = io::read_mask(ws / "segmentation/lungs.nii.gz");
  const Grid& g = lungs.grid;
  const json names = read_json_file(ws / "segmentation/labels.json").at("lungs");
  DcmSegmentation* raw = nullptr;
  ASSERT_TRUE(DcmSegmentation::loadFile(file.c_str(), raw).good());
  std::unique_ptr<DcmSegmentation> seg(raw);
  const auto read = read_back(*seg, g, series);
  ASSERT_FALSE(read.empty());
  std::size_t compared = 0;
  bool bronchus = false;  // the airways coded as Bronchus (SCT 955009)
  for (const auto& [number, vol] : read) {
    OFString label, code;
    seg->getSegment(number)->getSegmentLabel(label);
    seg->getSegment(number)->getSegmentedPropertyTypeCode().getCodeValue(code);
    const std::string name = label.c_str();
    if (name == "airways") bronchus = code == "955009";
    if (name.rfind("nodule", 0) == 0 || name == "other lesions") continue;  // the oracle checks them together
    const auto want = expected(name, ws / "segmentation", names, lungs);
    std::size_t differ = 0;
    for (std::size_t i = 0; i < want.size(); ++i) differ += (vol[i] != 0) != (want[i] != 0);
    EXPECT_EQ(differ, 0u) << name;
    ++compared;
  }
  EXPECT_EQ(compared, names.size() + 2) << "every lung region, the airways and the vessels";
  EXPECT_TRUE(bronchus);

  expect_pydicom_agrees(file, dicom, ws);
}

// A DICOM series of the small phantom's CT (tests/oracles/write_dicom.py, pydicom), run with no
// targets: the export writes the anatomy, the SEG and an index saying there are no plans (it
// stopped with "no plan files ... run lungplan-plan first"). Then the stage's own tool on a
// workspace made from that series, with no config, writes the SEG as `lungplan run` does (it said
// "not written: the CT was not read from a DICOM series").
TEST(DicomSeg, NoTargetsStillExportsAndTheToolAloneWritesTheSeg) {
  test::TempDir dir("dicom-seg-phantom");
  test::write_text(dir / "phantom.yaml", "workspace: ph\ninput:\n  phantom: {seed: 3, preset: small}\n");
  auto r = test::run_tool("lungplan", "run " + (dir / "phantom.yaml").string() + " --until phantom -q");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  int status = -1;
  const std::string made =
      output_of(test::python() + " " + (test::source_dir() / "tests/oracles/write_dicom.py").string() + " " +
                    (dir / "ph/phantom/ct.nii.gz").string() + " " + (dir / "series").string() + " 2>&1",
                status);
  ASSERT_EQ(status, 0) << made;
  test::write_text(dir / "run.yaml", "workspace: ws\ninput:\n  ct: " + (dir / "series").string() +
                                         "\ntargets: {points: []}\nexport:\n  images: false\n  stl: false\n"
                                         "  ply: false\n");
  r = test::run_tool("lungplan", "run " + (dir / "run.yaml").string() + " -q");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const stdfs::path ws = dir / "ws";
  EXPECT_FALSE(stdfs::exists(ws / "plans/manifest.json"));
  EXPECT_TRUE(stdfs::exists(ws / "meshes/airways.obj"));
  EXPECT_TRUE(stdfs::exists(ws / "meshes/scene.mrml"));
  ASSERT_TRUE(stdfs::exists(ws / "meshes/segmentation.seg.dcm"));
  const json report = read_json_file(ws / "meshes/manifest.json").at("report");
  EXPECT_EQ(report.at("plans"), 0);
  EXPECT_TRUE(report.contains("no_plans")) << report.dump();
  EXPECT_NE(fs::read_text(ws / "qc/review/index.html").find("id=\"no-plans\""), std::string::npos);
  std::string verdict = output_of("dciodvfy " + (ws / "meshes/segmentation.seg.dcm").string() + " 2>&1", status);
  EXPECT_EQ(verdict.find("Error"), std::string::npos) << verdict;

  // The same workspace without its export, exported by lungplan-export alone.
  const stdfs::path alone = dir / "alone";
  stdfs::create_directories(alone);
  for (const char* f : {"segmentation", "skeleton", "reach", "qc"})
    stdfs::copy(ws / f, alone / f, stdfs::copy_options::recursive);
  stdfs::remove_all(alone / "qc/review");
  r = test::run_tool("lungplan-export", "--workspace " + alone.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json seg = read_json_file(alone / "meshes/manifest.json").at("report").at("dicom_seg");
  EXPECT_EQ(seg.value("file", std::string()), "meshes/segmentation.seg.dcm") << seg.dump();
  ASSERT_TRUE(stdfs::exists(alone / "meshes/segmentation.seg.dcm")) << seg.dump();
  verdict = output_of("dciodvfy " + (alone / "meshes/segmentation.seg.dcm").string() + " 2>&1", status);
  EXPECT_NE(verdict.find("Segmentation"), std::string::npos) << verdict;
  EXPECT_EQ(verdict.find("Error"), std::string::npos) << verdict;
}
