#include "core/nifti.hpp"

#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "core/parallel.hpp"

namespace lungplan::io {

namespace {

#pragma pack(push, 1)
struct Nifti1Header {  // the 348-byte NIfTI-1 header, little-endian
  std::int32_t sizeof_hdr = 348;
  char data_type[10] = {};
  char db_name[18] = {};
  std::int32_t extents = 0;
  std::int16_t session_error = 0;
  char regular = 'r';
  char dim_info = 0;
  std::int16_t dim[8] = {};
  float intent_p1 = 0, intent_p2 = 0, intent_p3 = 0;
  std::int16_t intent_code = 0;
  std::int16_t datatype = 0;
  std::int16_t bitpix = 0;
  std::int16_t slice_start = 0;
  float pixdim[8] = {};
  float vox_offset = 352;
  float scl_slope = 1, scl_inter = 0;
  std::int16_t slice_end = 0;
  char slice_code = 0;
  char xyzt_units = 2 | 8;  // mm, s
  float cal_max = 0, cal_min = 0, slice_duration = 0, toffset = 0;
  std::int32_t glmax = 0, glmin = 0;
  char descrip[80] = {};
  char aux_file[24] = {};
  std::int16_t qform_code = 1, sform_code = 1;  // scanner-based
  float quatern_b = 0, quatern_c = 0, quatern_d = 0;
  float qoffset_x = 0, qoffset_y = 0, qoffset_z = 0;
  float srow_x[4] = {}, srow_y[4] = {}, srow_z[4] = {};
  char intent_name[16] = {};
  char magic[4] = {'n', '+', '1', '\0'};
};
#pragma pack(pop)
static_assert(sizeof(Nifti1Header) == 348, "NIfTI-1 header must be 348 bytes");

Nifti1Header make_header(const Grid& g, NiftiType type) {
  Nifti1Header h;
  h.dim[0] = 3;
  for (int d = 0; d < 3; ++d) {
    if (g.size[std::size_t(d)] > 32767) throw_internal("volume too large for NIfTI-1");
    h.dim[d + 1] = std::int16_t(g.size[std::size_t(d)]);
    h.pixdim[d + 1] = float(g.spacing[d]);
  }
  for (int d = 4; d < 8; ++d) h.dim[d] = 1;
  h.datatype = std::int16_t(type);
  h.bitpix = type == NiftiType::u8 ? 8 : type == NiftiType::i16 ? 16 : 32;
  std::strncpy(h.descrip, "lungplan", sizeof h.descrip - 1);
  // NIfTI is RAS; ITK's direction and origin are LPS.
  const Mat3 flip = Eigen::Vector3d(-1, -1, 1).asDiagonal();
  Mat3 r = flip * g.direction;
  const Vec3 o = flip * g.origin;
  const Mat3 affine = r * g.spacing.asDiagonal();
  float* rows[3] = {h.srow_x, h.srow_y, h.srow_z};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) rows[i][j] = float(affine(i, j));
    rows[i][3] = float(o[i]);
  }
  // qform: a proper rotation and qfac = -1 when the axes are left-handed.
  double qfac = 1;
  if (r.determinant() < 0) {
    qfac = -1;
    r.col(2) *= -1;
  }
  h.pixdim[0] = float(qfac);
  double a = 1 + r(0, 0) + r(1, 1) + r(2, 2), b, c, d;
  if (a > 0.5) {
    a = 0.5 * std::sqrt(a);
    b = 0.25 * (r(2, 1) - r(1, 2)) / a;
    c = 0.25 * (r(0, 2) - r(2, 0)) / a;
    d = 0.25 * (r(1, 0) - r(0, 1)) / a;
  } else {  // rotations near 180 degrees
    const double xd = 1 + r(0, 0) - (r(1, 1) + r(2, 2)), yd = 1 + r(1, 1) - (r(0, 0) + r(2, 2)),
                 zd = 1 + r(2, 2) - (r(0, 0) + r(1, 1));
    if (xd > 1) {
      b = 0.5 * std::sqrt(xd), c = 0.25 * (r(0, 1) + r(1, 0)) / b, d = 0.25 * (r(0, 2) + r(2, 0)) / b,
      a = 0.25 * (r(2, 1) - r(1, 2)) / b;
    } else if (yd > 1) {
      c = 0.5 * std::sqrt(yd), b = 0.25 * (r(0, 1) + r(1, 0)) / c, d = 0.25 * (r(1, 2) + r(2, 1)) / c,
      a = 0.25 * (r(0, 2) - r(2, 0)) / c;
    } else {
      d = 0.5 * std::sqrt(zd), b = 0.25 * (r(0, 2) + r(2, 0)) / d, c = 0.25 * (r(1, 2) + r(2, 1)) / d,
      a = 0.25 * (r(1, 0) - r(0, 1)) / d;
    }
    if (a < 0) b = -b, c = -c, d = -d;
  }
  h.quatern_b = float(b), h.quatern_c = float(c), h.quatern_d = float(d);
  h.qoffset_x = float(o.x()), h.qoffset_y = float(o.y()), h.qoffset_z = float(o.z());
  return h;
}

// One complete gzip member holding `n` bytes.
std::vector<unsigned char> gzip_member(const unsigned char* in, std::size_t n) {
  z_stream zs{};
  if (deflateInit2(&zs, 1, Z_DEFLATED, 15 + 16, 8, Z_RLE) != Z_OK) throw_internal("zlib init failed");
  std::vector<unsigned char> out(deflateBound(&zs, uLong(n)) + 64);
  zs.next_in = const_cast<unsigned char*>(in);
  zs.avail_in = uInt(n);
  zs.next_out = out.data();
  zs.avail_out = uInt(out.size());
  const int rc = deflate(&zs, Z_FINISH);
  const std::size_t written = out.size() - zs.avail_out;
  deflateEnd(&zs);
  if (rc != Z_STREAM_END) throw_internal("zlib compression failed");
  out.resize(written);
  return out;
}

std::uint32_t swap32(std::uint32_t v) { return __builtin_bswap32(v); }

template <class Raw>
void convert_block(const unsigned char* raw, std::size_t n, double slope, double inter, VoxelOut out, void* dst,
                   std::size_t offset, bool* out_of_range) {
  for (std::size_t q = 0; q < n; ++q) {
    Raw r;
    std::memcpy(&r, raw + q * sizeof(Raw), sizeof(Raw));
    const double v = double(r) * slope + inter;
    switch (out) {
      case VoxelOut::i16:
        static_cast<std::int16_t*>(dst)[offset + q] = std::int16_t(std::clamp(std::round(v), -32768.0, 32767.0));
        break;
      case VoxelOut::f32: static_cast<float*>(dst)[offset + q] = float(v); break;
      case VoxelOut::u8:
        if (v < 0 || v > 255 || v != std::floor(v)) *out_of_range = true;
        static_cast<std::uint8_t*>(dst)[offset + q] = std::uint8_t(std::clamp(v, 0.0, 255.0));
        break;
    }
  }
}

}  // namespace

bool read_nifti_voxels(const std::filesystem::path& path, VoxelOut out, void* buffer, std::size_t count,
                       bool* out_of_range) {
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) return false;
  struct Closer {
    gzFile f;
    ~Closer() { gzclose(f); }
  } closer{f};
  gzbuffer(f, 1 << 20);
  Nifti1Header h;
  if (gzread(f, &h, sizeof h) != int(sizeof h)) return false;
  if (h.sizeof_hdr != 348 || swap32(std::uint32_t(h.sizeof_hdr)) == 348) return false;  // NIfTI-2 or big-endian: ITK
  if (std::memcmp(h.magic, "n+1", 4) != 0) return false;  // a .hdr/.img pair: ITK
  std::size_t voxels = 1;
  for (int d = 1; d <= std::max<int>(1, h.dim[0]) && d < 8; ++d) voxels *= std::size_t(std::max<std::int16_t>(1, h.dim[d]));
  if (voxels != count) return false;
  std::size_t bytes_per = 0;
  switch (h.datatype) {
    case 2: case 256: bytes_per = 1; break;
    case 4: case 512: bytes_per = 2; break;
    case 8: case 768: case 16: bytes_per = 4; break;
    case 64: bytes_per = 8; break;
    default: return false;
  }
  const double slope = (h.scl_slope != 0 && std::isfinite(h.scl_slope)) ? h.scl_slope : 1.0;
  const double inter = (h.scl_slope != 0 && std::isfinite(h.scl_inter)) ? h.scl_inter : 0.0;
  // Skip extensions up to the data.
  const auto offset = std::size_t(h.vox_offset);
  std::vector<unsigned char> skip(offset > sizeof h ? offset - sizeof h : 0);
  if (!skip.empty() && gzread(f, skip.data(), unsigned(skip.size())) != int(skip.size()))
    throw_input("'" + path.string() + "' is truncated: it ends inside its header extensions");
  bool bad = false;
  constexpr std::size_t kBlock = std::size_t(4) << 20;
  std::vector<unsigned char> raw(kBlock * bytes_per);
  for (std::size_t done = 0; done < count;) {
    const std::size_t n = std::min(kBlock, count - done);
    const int got = gzread(f, raw.data(), unsigned(n * bytes_per));
    if (got < 0 || std::size_t(got) != n * bytes_per) {
      int err = 0;
      const char* msg = gzerror(f, &err);
      throw_input("'" + path.string() + "' is truncated or corrupt: voxel data ends after " +
                  std::to_string(done * bytes_per + std::size_t(std::max(got, 0))) + " of " +
                  std::to_string(count * bytes_per) + " bytes" + (err != Z_OK && msg ? std::string(" (") + msg + ")" : ""));
    }
    switch (h.datatype) {
      case 2: convert_block<std::uint8_t>(raw.data(), n, slope, inter, out, buffer, done, &bad); break;
      case 256: convert_block<std::int8_t>(raw.data(), n, slope, inter, out, buffer, done, &bad); break;
      case 4: convert_block<std::int16_t>(raw.data(), n, slope, inter, out, buffer, done, &bad); break;
      case 512: convert_block<std::uint16_t>(raw.data(), n, slope, inter, out, buffer, done, &bad); break;
      case 8: convert_block<std::int32_t>(raw.data(), n, slope, inter, out, buffer, done, &bad); break;
      case 768: convert_block<std::uint32_t>(raw.data(), n, slope, inter, out, buffer, done, &bad); break;
      case 16: convert_block<float>(raw.data(), n, slope, inter, out, buffer, done, &bad); break;
      case 64: convert_block<double>(raw.data(), n, slope, inter, out, buffer, done, &bad); break;
    }
    done += n;
  }
  if (out_of_range) *out_of_range = bad;
  return true;
}

void write_nifti(const std::filesystem::path& path, const Grid& grid, NiftiType type, const void* data) {
  const Nifti1Header header = make_header(grid, type);
  const std::size_t bytes = grid.voxel_count() * std::size_t(header.bitpix / 8);
  std::vector<unsigned char> head(352, 0);
  std::memcpy(head.data(), &header, sizeof header);  // then 4 zero bytes: no extensions
  std::ofstream out(path, std::ios::binary);
  if (!out) throw_internal("cannot write '" + path.string() + "'");
  const std::string name = path.filename().string();
  const bool gz = name.size() > 3 && name.compare(name.size() - 3, 3, ".gz") == 0;
  const auto* src = static_cast<const unsigned char*>(data);
  if (!gz) {
    out.write(reinterpret_cast<const char*>(head.data()), std::streamsize(head.size()));
    out.write(reinterpret_cast<const char*>(src), std::streamsize(bytes));
  } else {
    constexpr std::size_t kChunk = std::size_t(8) << 20;
    const std::size_t chunks = (bytes + kChunk - 1) / kChunk;
    std::vector<std::vector<unsigned char>> parts(chunks + 1);
    parts[0] = gzip_member(head.data(), head.size());
    parallel_for(0, std::int64_t(chunks), [&](std::int64_t b, std::int64_t e) {
      for (std::int64_t c = b; c < e; ++c) {
        const std::size_t off = std::size_t(c) * kChunk;
        parts[std::size_t(c) + 1] = gzip_member(src + off, std::min(kChunk, bytes - off));
      }
    });
    for (const auto& p : parts) out.write(reinterpret_cast<const char*>(p.data()), std::streamsize(p.size()));
  }
  out.flush();
  if (!out) throw_internal("cannot write '" + path.string() + "' (disk full?)");
}

}  // namespace lungplan::io
