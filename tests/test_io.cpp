// Volume I/O: round trips keep geometry, bad files are input errors, masks resample by world position.
#include <cstdlib>
#include <fstream>
#include <random>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "core/error.hpp"
#include "core/io.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
using lungplan::test::TempDir;

namespace {

Grid oblique_grid() {
  Grid g;
  g.size = {23, 17, 11};
  g.spacing = Vec3(0.7, 0.8, 1.25);
  g.origin = Vec3(-12.5, 30.25, -101.0);
  g.direction = Eigen::AngleAxisd(0.3, Vec3(1, 2, 3).normalized()).toRotationMatrix();
  return g;
}

template <class T>
Volume<T> random_volume(const Grid& g, int lo, int hi, unsigned seed) {
  Volume<T> v(g);
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> dist(lo, hi);
  for (auto& x : v.data) x = T(dist(rng));
  return v;
}

void expect_same_grid(const Grid& a, const Grid& b) {
  EXPECT_EQ(a.size, b.size);
  EXPECT_LT((a.spacing - b.spacing).cwiseAbs().maxCoeff(), 1e-5);
  EXPECT_LT((a.origin - b.origin).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_LT((a.direction - b.direction).cwiseAbs().maxCoeff(), 1e-5);
}

ExitCode error_code_of(const std::function<void()>& fn, std::string* message) {
  try {
    fn();
  } catch (const Error& e) {
    if (message) *message = e.full_message();
    return e.code();
  }
  return ExitCode::ok;
}

}  // namespace

class RoundTrip : public ::testing::TestWithParam<std::string> {};

TEST_P(RoundTrip, CtKeepsValuesAndGeometry) {
  TempDir dir("io");
  const Grid g = oblique_grid();
  const auto ct = random_volume<std::int16_t>(g, -1024, 3000, 1);
  const auto path = dir / ("ct" + GetParam());
  io::write(path, ct);
  io::CtInfo info;
  const CtVolume back = io::read_ct(path, &info);
  expect_same_grid(back.grid, g);
  EXPECT_EQ(back.data, ct.data);
  EXPECT_FALSE(info.format.empty());
}

TEST_P(RoundTrip, MaskAndFloatKeepValues) {
  TempDir dir("io");
  const Grid g = oblique_grid();
  const auto mask = random_volume<std::uint8_t>(g, 0, 5, 2);
  io::write(dir / ("m" + GetParam()), mask);
  const Mask back = io::read_mask(dir / ("m" + GetParam()));
  expect_same_grid(back.grid, g);
  EXPECT_EQ(back.data, mask.data);
  FloatVolume f(g);
  for (std::size_t n = 0; n < f.data.size(); ++n) f.data[n] = float(n) * 0.25f - 3.0f;
  io::write(dir / ("f" + GetParam()), f);
  EXPECT_EQ(io::read_float(dir / ("f" + GetParam())).data, f.data);
}

INSTANTIATE_TEST_SUITE_P(Formats, RoundTrip, ::testing::Values(".nii.gz", ".nii", ".nrrd", ".mha"),
                         [](const auto& param_info) {
                           std::string s = param_info.param.substr(1);
                           std::replace(s.begin(), s.end(), '.', '_');
                           return s;
                         });

TEST(Io, NiftiCarriesItsProvenanceAndTheVoxelsStayTheSame) {
  TempDir dir("io");
  const Grid g = oblique_grid();
  const auto mask = random_volume<std::uint8_t>(g, 0, 5, 4);
  const Provenance origin{"segmentation", "0123456789abcdef", {{"segmentation.lung_threshold_hu", -400}}};
  for (const std::string ext : {".nii.gz", ".nii"}) {
    const auto path = dir / ("p" + ext);
    io::write(path, mask, origin);
    const Mask back = io::read_mask(path);
    expect_same_grid(back.grid, g);
    EXPECT_EQ(back.data, mask.data) << ext;
    const auto p = io::read_provenance(path);
    ASSERT_TRUE(p.has_value()) << ext;
    EXPECT_EQ(p->at("tool"), "lungplan");
    EXPECT_EQ(p->at("stage"), "segmentation");
    EXPECT_EQ(p->at("fingerprint"), "0123456789abcdef");
    EXPECT_EQ(p->at("settings").at("segmentation.lung_threshold_hu"), -400);
    EXPECT_FALSE(p->at("version").get<std::string>().empty());
  }
  // Without one, no extension and nothing to read back.
  io::write(dir / "plain.nii.gz", mask);
  EXPECT_FALSE(io::read_provenance(dir / "plain.nii.gz").has_value());
  EXPECT_EQ(io::read_mask(dir / "plain.nii.gz").data, mask.data);
  // JSON files carry it as their "provenance" object.
  write_json_atomic(dir / "t.json", stamped(json{{"a", 1}}, origin));
  const auto pj = io::read_provenance(dir / "t.json");
  ASSERT_TRUE(pj.has_value());
  EXPECT_EQ(pj->at("stage"), "segmentation");
}

TEST(Io, AlwaysWritesWholeFilesAndNoTemporaries) {
  TempDir dir("io");
  io::write(dir / "a.nii.gz", random_volume<std::uint8_t>(oblique_grid(), 0, 1, 3));
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir.path())) {
    ++files;
    EXPECT_EQ(e.path().filename(), "a.nii.gz");
  }
  EXPECT_EQ(files, 1);
}

TEST(Io, BadFilesAreInputErrorsNamingTheFile) {
  TempDir dir("io");
  std::string msg;
  EXPECT_EQ(error_code_of([&] { io::read_ct(dir / "missing.nii.gz"); }, &msg), ExitCode::input);
  EXPECT_NE(msg.find("missing.nii.gz"), std::string::npos) << msg;

  // A truncated .nii.gz: the header survives, the voxels do not.
  io::write(dir / "whole.nii.gz", random_volume<std::int16_t>(oblique_grid(), -1000, 1000, 4));
  const std::string bytes = test::read_text(dir / "whole.nii.gz");
  test::write_text(dir / "cut.nii.gz", bytes.substr(0, bytes.size() / 3));
  EXPECT_EQ(error_code_of([&] { io::read_ct(dir / "cut.nii.gz"); }, &msg), ExitCode::input);
  EXPECT_NE(msg.find("cut.nii.gz"), std::string::npos) << msg;

  test::write_text(dir / "junk.nii.gz", "this is not a volume");
  EXPECT_EQ(error_code_of([&] { io::read_ct(dir / "junk.nii.gz"); }, &msg), ExitCode::input);

  std::filesystem::create_directories(dir / "empty_series");
  test::write_text(dir / "empty_series/readme.txt", "no DICOM here");
  EXPECT_EQ(error_code_of([&] { io::read_ct(dir / "empty_series"); }, &msg), ExitCode::input);
  EXPECT_NE(msg.find("holds no DICOM series"), std::string::npos) << msg;
}

TEST(Io, MaskWithLargeValuesIsRejected) {
  TempDir dir("io");
  io::write(dir / "labels.nii.gz", random_volume<std::int16_t>(oblique_grid(), 0, 400, 5));
  std::string msg;
  EXPECT_EQ(error_code_of([&] { io::read_mask(dir / "labels.nii.gz"); }, &msg), ExitCode::input);
  EXPECT_NE(msg.find("not a mask"), std::string::npos) << msg;
}

TEST(Io, CropOnAnotherGridIsResampledThroughWorldCoordinates) {
  TempDir dir("io");
  Grid ref;
  ref.size = {40, 30, 20};
  ref.spacing = Vec3(1.0, 1.0, 2.0);
  ref.origin = Vec3(10, 20, 30);
  ref.direction = Vec3(-1, -1, 1).asDiagonal();
  // A crop of the reference starting at index (5, 7, 3), stored with its axes flipped back.
  Grid crop;
  crop.size = {10, 8, 6};
  crop.spacing = ref.spacing;
  crop.direction = Mat3::Identity();
  crop.origin = ref.to_world(Vec3(5 + 9, 7 + 7, 3));  // its index 0 is the crop's far corner in x and y
  Mask m(crop, 0);
  m(0, 0, 0) = 1;  // world = ref index (14, 14, 3)
  m(9, 7, 5) = 2;  // world = ref index (5, 7, 8)
  io::write(dir / "crop.nii.gz", m);
  const Mask on_ref = io::read_mask_on_grid(dir / "crop.nii.gz", ref);
  EXPECT_TRUE(on_ref.grid.same_as(ref));
  EXPECT_EQ(on_ref(14, 14, 3), 1);
  EXPECT_EQ(on_ref(5, 7, 8), 2);
  std::uint64_t nonzero = 0;
  for (auto v : on_ref.data) nonzero += v != 0;
  EXPECT_EQ(nonzero, 2u);
}

TEST(Io, GridsThatDoNotOverlapOrDisagreeInOrientationAreErrors) {
  TempDir dir("io");
  Grid ref;
  ref.size = {20, 20, 20};
  Grid far = ref;
  far.origin = Vec3(500, 0, 0);
  io::write(dir / "far.nii.gz", Mask(far, 1));
  std::string msg;
  EXPECT_EQ(error_code_of([&] { io::read_mask_on_grid(dir / "far.nii.gz", ref); }, &msg), ExitCode::input);
  EXPECT_NE(msg.find("does not overlap"), std::string::npos) << msg;
  Grid tilted = ref;
  tilted.direction = Eigen::AngleAxisd(0.2, Vec3::UnitZ()).toRotationMatrix();
  io::write(dir / "tilted.nii.gz", Mask(tilted, 1));
  EXPECT_EQ(error_code_of([&] { io::read_mask_on_grid(dir / "tilted.nii.gz", ref); }, &msg), ExitCode::input);
  EXPECT_NE(msg.find("oriented differently"), std::string::npos) << msg;
}

// A DICOM series as pydicom writes it (tests/oracles/write_dicom.py) reads as the NIfTI it was made
// from, voxel for voxel, on the same grid; so does it with one slice stored the ways scanners
// differ (tests/oracles/vary_dicom.py: rescaled, 12 of 16 bits with junk above the high bit, big
// endian). A slice that is not one grey sample per pixel of 8 or 16 bits, holds several frames or
// has short pixel data is an input error naming it. SamplesPerPixel 5 aborted the process when
// GDCM read the voxels (fuzz/fuzz_dicom.cpp found it); DCMTK reads them now.
TEST(Io, DicomSeriesReadsAsWrittenAndOddSlicesAreReadOrRefusedByName) {
  TempDir dir("io-dicom");
  Grid g;
  g.size = {14, 11, 6};
  g.spacing = Vec3(0.7, 0.8, 1.25);
  g.origin = Vec3(-20.5, 31.0, -140.0);
  CtVolume ct = random_volume<std::int16_t>(g, -1024, 2000, 9);
  for (auto& v : ct.data) v = std::int16_t(v - v % 2);  // even, for the rescaled slice
  io::write(dir / "ct.nii.gz", ct);
  const auto make_series = [&](const std::string& name) {
    const std::string cmd = test::python() + " " + (test::source_dir() / "tests/oracles/write_dicom.py").string() +
                            " " + (dir / "ct.nii.gz").string() + " " + (dir / name).string() + " >/dev/null";
    EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
    return dir / name;
  };
  const auto vary = [&](const std::filesystem::path& file, const std::string& kind) {
    const std::string cmd = test::python() + " " + (test::source_dir() / "tests/oracles/vary_dicom.py").string() + " " +
                            file.string() + " " + kind;
    EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  };
  const auto expect_as_written = [&](const std::filesystem::path& series) {
    const CtVolume read = io::read_ct(series);
    expect_same_grid(read.grid, ct.grid);
    ASSERT_EQ(read.data.size(), ct.data.size());
    std::size_t differ = 0;
    for (std::size_t n = 0; n < ct.data.size(); ++n) differ += read.data[n] != ct.data[n];
    EXPECT_EQ(differ, 0u) << series;
  };
  expect_as_written(make_series("plain"));
  for (const char* kind : {"rescaled", "packed12", "bigendian"}) {
    const auto series = make_series(kind);
    vary(series / "slice-0002.dcm", kind);
    expect_as_written(series);
  }
  for (const auto& [kind, says] : std::vector<std::pair<std::string, std::string>>{{"samples5", "5 sample(s)"},
                                                                                   {"bits12", "BitsAllocated is 12"},
                                                                                   {"short", "holds 77 of the 154"},
                                                                                   {"frames3", "3 frames"}}) {
    const auto series = make_series(kind);
    vary(series / "slice-0003.dcm", kind);
    std::string msg;
    EXPECT_EQ(error_code_of([&] { io::read_ct(series); }, &msg), ExitCode::input) << kind;
    EXPECT_NE(msg.find("slice-0003.dcm"), std::string::npos) << kind << ": " << msg;
    EXPECT_NE(msg.find(says), std::string::npos) << kind << ": " << msg;
  }
}

TEST(IoData, RicordDicomSeriesReadsAsHounsfieldUnits) {
  LUNGPLAN_REQUIRE_DATA(dicom, "ricord-chest-ct/dicom");
  io::CtInfo info;
  const CtVolume ct = io::read_ct(dicom, &info);
  EXPECT_EQ(ct.grid.size, (Index3{512, 512, 255}));
  EXPECT_NEAR(ct.grid.spacing.x(), 0.703, 0.001);
  EXPECT_NEAR(ct.grid.spacing.y(), 0.703, 0.001);
  EXPECT_NEAR(ct.grid.spacing.z(), 1.25, 0.001);
  EXPECT_EQ(info.format, "DICOM");
  EXPECT_EQ(info.modality, "CT");
  EXPECT_EQ(info.files, 255u);
  // The folder's one series, chosen as the thinnest complete axial CT; its slices sorted along the
  // normal: the origin is the lowest slice's position (1-255.dcm, z -349.25 mm), +z upward.
  EXPECT_EQ(info.series.size(), 1u);
  EXPECT_NE(info.chosen_why.find("thinnest complete axial CT series (1.25 mm"), std::string::npos) << info.chosen_why;
  EXPECT_EQ(info.sop_instances.size(), 255u);
  EXPECT_FALSE(info.frame_of_reference.empty());
  EXPECT_NEAR(ct.grid.origin.x(), -192.2, 1e-3);
  EXPECT_NEAR(ct.grid.origin.y(), -180.0, 1e-3);
  EXPECT_NEAR(ct.grid.origin.z(), -349.25, 1e-3);
  EXPECT_NEAR(ct.grid.direction(2, 2), 1.0, 1e-9);
  const auto [lo, hi] = std::minmax_element(ct.data.begin(), ct.data.end());
  EXPECT_LE(*lo, -1000);
  EXPECT_GE(*lo, -3100);
  EXPECT_GE(*hi, 500);  // bone
  EXPECT_LE(*hi, 4000);
  // Outside air in the corner voxel.
  EXPECT_LT(ct(2, 2, 127), -900);
}

// A slice removed from the RICORD series: the read is refused, naming the gap and the files round
// it, instead of stacking the slices closer (which shifted the anatomy below the gap by 1.25 mm);
// asked to resample, the volume has its 255 slices on the original grid, the missing one the mean
// of its neighbours and every other one as read from the whole series.
TEST(IoData, DicomMissingSliceIsRefusedNamingTheGapOrResampledWhenAsked) {
  LUNGPLAN_REQUIRE_DATA(dicom, "ricord-chest-ct/dicom");
  test::TempDir dir("dicomgap");
  for (const auto& e : std::filesystem::directory_iterator(dicom))
    if (e.path().filename() != "1-128.dcm")
      std::filesystem::create_symlink(e.path(), dir / e.path().filename().string());
  try {
    (void)io::read_ct(dir.path());
    ADD_FAILURE() << "a series with a slice missing was read";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::input);
    EXPECT_NE(std::string(e.what()).find("1 slice(s) missing between 1-129.dcm"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("1-127.dcm"), std::string::npos) << e.what();
  }
  const CtVolume whole = io::read_ct(dicom);
  io::CtInfo info;
  const CtVolume mended = io::read_ct(dir.path(), &info, {std::nullopt, true});
  EXPECT_NE(info.chosen_why.find("resampled onto even steps"), std::string::npos) << info.chosen_why;
  ASSERT_EQ(mended.grid.size, whole.grid.size);
  EXPECT_TRUE(mended.grid.same_as(whole.grid)) << mended.grid.describe() << " vs " << whole.grid.describe();
  const std::size_t plane = std::size_t(whole.grid.size[0] * whole.grid.size[1]);
  const std::size_t gap = 127;  // 1-128.dcm, counted from the lowest slice
  std::size_t differ = 0, off = 0;
  for (std::size_t k = 0; k < std::size_t(whole.grid.size[2]); ++k)
    for (std::size_t n = 0; n < plane; ++n) {
      const std::size_t i = k * plane + n;
      if (k != gap) {
        differ += mended.data[i] != whole.data[i];
      } else {
        const double mean = 0.5 * (double(whole.data[i - plane]) + double(whole.data[i + plane]));
        off += std::abs(double(mended.data[i]) - mean) > 0.5;
      }
    }
  EXPECT_EQ(differ, 0u);
  EXPECT_EQ(off, 0u);
}

TEST(IoData, MedMpdMaskKeepsItsRasAffineAsLps) {
  LUNGPLAN_REQUIRE_DATA(mask, "med-mpd/Patient5/bronchialTree.nii.gz");
  const Mask m = io::read_mask(mask);
  EXPECT_EQ(m.grid.size, (Index3{512, 390, 429}));
  // The NIfTI affine is +x +y in RAS, so -x -y in LPS.
  EXPECT_NEAR(m.grid.direction(0, 0), -1.0, 1e-6);
  EXPECT_NEAR(m.grid.direction(1, 1), -1.0, 1e-6);
  EXPECT_NEAR(m.grid.direction(2, 2), 1.0, 1e-6);
  EXPECT_NEAR(m.grid.origin.x(), 136.231, 0.01);
  std::uint64_t n = 0;
  for (auto v : m.data) n += v;
  EXPECT_EQ(n, 213300u);
}
