#include "core/io.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include <Eigen/Geometry>

#include "core/dicom.hpp"
#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/headers.hpp"
#include "core/itk_bridge.hpp"
#include "core/nifti.hpp"
#include "core/parallel.hpp"

namespace lungplan::io {

namespace stdfs = std::filesystem;

namespace {

// Limits a volume's header must meet before anything is allocated from it.
constexpr double kMinSpacingMm = 1e-3, kMaxSpacingMm = 1e3;
constexpr double kMaxVoxels = 2e9;  // 2 GB as a mask; real chest CTs hold about 1e8

Grid to_grid(const bridge::Geometry& b, const std::string& path) {
  Grid g;
  for (int d = 0; d < 3; ++d) {
    g.size[std::size_t(d)] = b.size[std::size_t(d)];
    g.spacing[d] = b.spacing[std::size_t(d)];
    g.origin[d] = b.origin[std::size_t(d)];
    for (int r = 0; r < 3; ++r) g.direction(r, d) = b.direction[std::size_t(r * 3 + d)];
  }
  if (!std::isfinite(g.spacing.sum()) || g.spacing.minCoeff() < kMinSpacingMm || g.spacing.maxCoeff() > kMaxSpacingMm)
    throw_input("'" + path + "' has a voxel spacing of (" + std::to_string(g.spacing.x()) + ", " +
                std::to_string(g.spacing.y()) + ", " + std::to_string(g.spacing.z()) +
                ") mm; each must be finite, from 0.001 to 1000 mm");
  if (!g.origin.allFinite()) throw_input("'" + path + "' has an origin that is not finite");
  if (!g.direction.allFinite() || !(std::abs(std::abs(g.direction.determinant()) - 1.0) <= 1e-3))
    throw_input("'" + path + "' has a direction matrix that is not a rotation");
  for (int d = 0; d < 3; ++d)
    if (g.size[std::size_t(d)] < 1) throw_input("'" + path + "' holds no voxels");
  if (double(g.size[0]) * double(g.size[1]) * double(g.size[2]) > kMaxVoxels)
    throw_input("'" + path + "' claims " + std::to_string(g.size[0]) + " x " + std::to_string(g.size[1]) + " x " +
                std::to_string(g.size[2]) + " voxels, more than lungplan reads (" +
                std::to_string(std::int64_t(kMaxVoxels)) + ")");
  return g;
}

bridge::Geometry to_bridge(const Grid& g) {
  bridge::Geometry b;
  for (int d = 0; d < 3; ++d) {
    b.size[std::size_t(d)] = g.size[std::size_t(d)];
    b.spacing[std::size_t(d)] = g.spacing[d];
    b.origin[std::size_t(d)] = g.origin[d];
    for (int r = 0; r < 3; ++r) b.direction[std::size_t(r * 3 + d)] = g.direction(r, d);
  }
  return b;
}

bool is_nifti_name(const stdfs::path& path);

// Before ITK opens a file: it exists and is a regular file or a folder (a FIFO would hang the
// reader), a NIfTI header is sound (ITK aborts on a NaN sform and reads a bad vox_offset), and a
// NRRD or MetaImage header claims no more voxel data than its file holds (core/headers.hpp).
void check_volume_path(const stdfs::path& path) {
  std::error_code ec;
  const auto st = stdfs::status(path, ec);
  if (ec || !stdfs::exists(st)) throw_input("'" + path.string() + "': no such file or folder");
  if (stdfs::is_directory(st)) return;
  if (!stdfs::is_regular_file(st))
    throw_input("'" + path.string() + "' is not a regular file (a FIFO, socket or device cannot be read as a volume)");
  if (is_nifti_name(path)) validate_nifti(path);
  if (is_nrrd_name(path)) validate_nrrd(path);
  if (is_metaimage_name(path)) validate_metaimage(path);
}

bridge::Geometry checked_header(const stdfs::path& path, std::string* format) {
  check_volume_path(path);
  return bridge::read_header(path.string(), format);
}

// Voxels of a single-file volume: NIfTI through our reader (which detects truncation),
// anything else, or a NIfTI variant it does not handle, through ITK.
void read_file_voxels(const stdfs::path& path, bridge::Type type, void* buffer, std::size_t count, bool* out_of_range) {
  const VoxelOut out = type == bridge::Type::u8    ? VoxelOut::u8
                       : type == bridge::Type::i16 ? VoxelOut::i16
                                                   : VoxelOut::f32;
  if (is_nifti_name(path) && read_nifti_voxels(path, out, buffer, count, out_of_range)) return;
  bridge::read_voxels(path.string(), type, buffer, count, out_of_range);
}

bool is_nifti_name(const stdfs::path& path) {
  const std::string n = path.filename().string();
  auto ends = [&](const std::string& suffix) {
    return n.size() >= suffix.size() && n.compare(n.size() - suffix.size(), suffix.size(), suffix) == 0;
  };
  return ends(".nii") || ends(".nii.gz");
}

// NIfTI through our parallel writer, every other format through ITK.
template <class T>
void write_volume(const stdfs::path& path, const Volume<T>& v, bridge::Type type, NiftiType nifti_type,
                  const Provenance& provenance) {
  if (v.data.size() != v.grid.voxel_count())
    throw_internal("volume for '" + path.string() + "' has the wrong number of voxels");
  fs::AtomicFile file(path);
  if (is_nifti_name(path))
    write_nifti(file.path(), v.grid, nifti_type, v.data.data(), provenance.empty() ? "" : provenance.to_json().dump());
  else
    bridge::write_volume(file.path().string(), to_bridge(v.grid), type, v.data.data());
  file.commit();
}

double axis_angle_deg(const Vec3& a, const Vec3& b) {
  const double c = std::clamp(std::abs(a.normalized().dot(b.normalized())), 0.0, 1.0);
  return std::acos(c) * 180.0 / M_PI;
}

}  // namespace

bool is_volume_path(const stdfs::path& path) { return bridge::can_read(path.string()); }

namespace {

// The series' slices resampled onto even steps along their normal (linear between the two slices
// round each new one), from its first slice to its last: for a series with a missing slice or
// uneven steps, read slice by slice in `ct`.
CtVolume resample_slices(const CtVolume& ct, const DicomSeries& s) {
  const double step = s.step_mm, first = s.positions.front(), last = s.positions.back();
  const auto n = std::int64_t(std::llround((last - first) / step)) + 1;
  Grid g = ct.grid;
  g.size[2] = n;
  g.spacing.z() = step;
  CtVolume out(g);
  const std::size_t plane = std::size_t(g.size[0] * g.size[1]);
  std::size_t i = 0;
  for (std::int64_t k = 0; k < n; ++k) {
    const double t = first + double(k) * step;
    while (i + 2 < s.positions.size() && s.positions[i + 1] < t) ++i;
    const double a = s.positions[i], b = s.positions[i + 1];
    const double w = std::clamp((t - a) / (b - a), 0.0, 1.0);
    const std::int16_t* lo = ct.data.data() + i * plane;
    const std::int16_t* hi = lo + plane;
    std::int16_t* dst = out.data.data() + std::size_t(k) * plane;
    for (std::size_t n2 = 0; n2 < plane; ++n2)
      dst[n2] = std::int16_t(std::lround((1.0 - w) * double(lo[n2]) + w * double(hi[n2])));
  }
  return out;
}

CtVolume read_dicom_folder(const stdfs::path& path, CtInfo* info, const DicomOptions& options) {
  const DicomFolder folder = scan_dicom_folder(path);
  const DicomChoice choice = choose_series(folder, options.series, options.resample);
  const DicomSeries& s = folder.series[choice.index];
  std::vector<std::int16_t> hu;
  CtVolume ct;
  ct.grid = to_grid(to_bridge(read_dicom_series(s, hu)), path.string());  // the limits of any volume
  ct.data = std::move(hu);
  if (choice.resample) ct = resample_slices(ct, s);
  if (info) {
    info->format = "DICOM";
    info->modality = s.modality;
    info->kernel = s.kernel;
    info->series_description = s.description;
    info->series_uid = s.uid;
    info->files = s.files.size();
    for (const auto& x : folder.series) info->series.push_back(x.to_json());
    info->skipped = folder.skipped;
    info->chosen_why = choice.why;
    info->frame_of_reference = s.frame_of_reference;
    info->sop_instances = s.sop_instances;
    info->table = folder.table();
  }
  return ct;
}

}  // namespace

CtVolume read_ct(const stdfs::path& path, CtInfo* info, const DicomOptions& dicom) {
  if (info) *info = CtInfo{}, info->source = path.string();
  check_volume_path(path);
  std::error_code ec;
  if (stdfs::is_directory(path, ec)) return read_dicom_folder(path, info, dicom);
  std::string format;
  CtVolume ct(to_grid(checked_header(path, &format), path.string()));
  read_file_voxels(path, bridge::Type::i16, ct.data.data(), ct.data.size(), nullptr);
  if (info) info->format = format;
  return ct;
}

Mask read_mask(const stdfs::path& path) {
  Mask m(to_grid(checked_header(path, nullptr), path.string()));
  bool out_of_range = false;
  read_file_voxels(path, bridge::Type::u8, m.data.data(), m.data.size(), &out_of_range);
  if (out_of_range) throw_input("'" + path.string() + "' is not a mask: it holds values outside the integers 0..255");
  return m;
}

FloatVolume read_float(const stdfs::path& path) {
  FloatVolume v(to_grid(checked_header(path, nullptr), path.string()));
  read_file_voxels(path, bridge::Type::f32, v.data.data(), v.data.size(), nullptr);
  return v;
}

Grid read_grid(const stdfs::path& path) { return to_grid(checked_header(path, nullptr), path.string()); }

Mask resample_to_grid(const Mask& src, const Grid& ref, const std::string& name, double max_angle_deg) {
  if (src.grid.same_as(ref)) return src.clone();
  // Orientation: each reference axis must match some source axis (up to sign) within the tolerance.
  for (int d = 0; d < 3; ++d) {
    double best = 180;
    for (int e = 0; e < 3; ++e) best = std::min(best, axis_angle_deg(ref.direction.col(d), src.grid.direction.col(e)));
    if (best > max_angle_deg) {
      throw_input("mask '" + name + "' is oriented differently from the reference grid (axis " + std::to_string(d) +
                  " differs by " + std::to_string(best) + " degrees, more than the " + std::to_string(max_angle_deg) +
                  " allowed); resample it onto the CT first");
    }
  }
  // Overlap of the physical boxes (voxel centres +- half a voxel).
  auto box = [](const Grid& g) {
    Eigen::AlignedBox3d b;
    for (int c = 0; c < 8; ++c) {
      const Vec3 idx((c & 1) ? double(g.size[0]) - 0.5 : -0.5, (c & 2) ? double(g.size[1]) - 0.5 : -0.5,
                     (c & 4) ? double(g.size[2]) - 0.5 : -0.5);
      b.extend(g.to_world(idx));
    }
    return b;
  };
  const auto a = box(src.grid), b = box(ref);
  if (!a.intersects(b) || a.intersection(b).volume() <= 0) {
    throw_input("mask '" + name + "' does not overlap the reference grid: mask covers " + src.grid.describe() +
                ", reference " + ref.describe());
  }
  Mask out(ref, 0);
  const Mat3 to_src = src.grid.index_to_world_matrix().inverse() * ref.index_to_world_matrix();
  const Vec3 offset = src.grid.index_to_world_matrix().inverse() * (ref.origin - src.grid.origin);
  for (std::int64_t k = 0; k < ref.size[2]; ++k)
    for (std::int64_t j = 0; j < ref.size[1]; ++j)
      for (std::int64_t i = 0; i < ref.size[0]; ++i) {
        const Vec3 c = to_src * Vec3(double(i), double(j), double(k)) + offset;
        const auto si = std::int64_t(std::llround(c.x())), sj = std::int64_t(std::llround(c.y())),
                   sk = std::int64_t(std::llround(c.z()));
        if (src.grid.contains(si, sj, sk)) out(i, j, k) = src(si, sj, sk);
      }
  return out;
}

Mask read_mask_on_grid(const stdfs::path& path, const Grid& reference, double max_angle_deg) {
  Mask m = read_mask(path);
  if (m.grid.same_as(reference)) return m;
  return resample_to_grid(m, reference, path.string(), max_angle_deg);
}

void write(const stdfs::path& path, const Mask& v, const Provenance& p) {
  write_volume(path, v, bridge::Type::u8, NiftiType::u8, p);
}
void write(const stdfs::path& path, const CtVolume& v, const Provenance& p) {
  write_volume(path, v, bridge::Type::i16, NiftiType::i16, p);
}
void write(const stdfs::path& path, const FloatVolume& v, const Provenance& p) {
  write_volume(path, v, bridge::Type::f32, NiftiType::f32, p);
}

std::optional<MappedFloatVolume> map_float(const stdfs::path& path) {
  std::error_code ec;
  const std::string name = path.filename().string();
  if (!stdfs::is_regular_file(path, ec) || name.size() < 4 || name.compare(name.size() - 4, 4, ".nii") != 0)
    return std::nullopt;
  Grid g;
  try {
    g = to_grid(checked_header(path, nullptr), path.string());
  } catch (const Error& e) {
    if (e.code() != ExitCode::input) throw;
    return std::nullopt;  // a broken file is not a mappable volume either
  }
  auto mapped = map_nifti_f32(path, g.voxel_count());
  if (!mapped) return std::nullopt;
  return MappedFloatVolume{g, mapped->data, std::move(mapped->owner)};
}

std::optional<json> read_provenance(const stdfs::path& path) {
  const auto parsed = [](const std::string& text) -> std::optional<json> {
    json j = json::parse(text, nullptr, false);
    if (j.is_discarded() || !j.is_object()) return std::nullopt;
    return j;
  };
  if (is_nifti_name(path)) {
    const auto comment = read_nifti_comment(path);
    return comment ? parsed(*comment) : std::nullopt;
  }
  const std::string text = fs::read_text(path);
  const auto ext = path.extension().string();
  if (ext == ".json") {
    auto j = parsed(text);
    if (j && j->contains("provenance")) return (*j)["provenance"];
    return std::nullopt;
  }
  if (ext == ".glb") {
    if (text.size() < 20 || text.compare(0, 4, "glTF") != 0) return std::nullopt;
    std::uint32_t len = 0;
    std::memcpy(&len, text.data() + 12, 4);
    auto j = parsed(text.substr(20, len));
    if (!j) return std::nullopt;
    const json p = j->value("/asset/extras/provenance"_json_pointer, json());
    return p.is_object() ? std::optional<json>(p) : std::nullopt;
  }
  // OBJ and PLY: a comment line "# lungplan provenance {...}" or "comment lungplan provenance {...}".
  const std::string tag = "lungplan provenance ";
  const auto at = text.find(tag);
  if (at == std::string::npos) return std::nullopt;
  const auto end = text.find('\n', at);
  return parsed(text.substr(at + tag.size(), end == std::string::npos ? std::string::npos : end - at - tag.size()));
}

}  // namespace lungplan::io
