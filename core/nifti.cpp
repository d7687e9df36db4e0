#include "core/nifti.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

#include <libdeflate.h>
#include <zlib.h>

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

// libdeflate's level for the pipeline's own volumes: level 1 is its fastest and still smaller
// than zlib's run-length strategy on masks and CT noise (bench: NIfTI write).
constexpr int kDeflateLevel = 1;

struct CompressorFree {
  void operator()(libdeflate_compressor* c) const { libdeflate_free_compressor(c); }
};
struct DecompressorFree {
  void operator()(libdeflate_decompressor* d) const { libdeflate_free_decompressor(d); }
};

// One complete gzip member (its bytes, not zero-filled first, and their count).
struct Member {
  std::unique_ptr<unsigned char[]> bytes;
  std::size_t size = 0;
};

// One complete gzip member holding `n` bytes.
Member gzip_member(const unsigned char* in, std::size_t n) {
  const std::unique_ptr<libdeflate_compressor, CompressorFree> c(libdeflate_alloc_compressor(kDeflateLevel));
  if (!c) throw_internal("libdeflate could not allocate a compressor");
  const std::size_t bound = libdeflate_gzip_compress_bound(c.get(), n);
  Member m{std::unique_ptr<unsigned char[]>(new unsigned char[bound]), 0};
  m.size = libdeflate_gzip_compress(c.get(), in, n, m.bytes.get(), bound);
  if (m.size == 0) throw_internal("libdeflate compression failed");
  return m;
}

// A file's bytes, mapped read-only (the page cache, not a copy).
class MappedFile {
 public:
  explicit MappedFile(const std::filesystem::path& path) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) return;
    struct stat st {};
    if (::fstat(fd, &st) == 0 && st.st_size > 0) {
      size_ = std::size_t(st.st_size);
      void* p = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
      if (p != MAP_FAILED) data_ = static_cast<const unsigned char*>(p);
    }
    ::close(fd);
  }
  ~MappedFile() {
    if (data_) ::munmap(const_cast<unsigned char*>(data_), size_);
  }
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  const unsigned char* data() const { return data_; }
  std::size_t size() const { return data_ ? size_ : 0; }

 private:
  const unsigned char* data_ = nullptr;
  std::size_t size_ = 0;
};

// A large scratch buffer, not zero-filled, in transparent huge pages where the kernel allows: a
// fresh 4 KB page costs a fault on first touch, and a volume's worth of them is a noticeable part
// of reading it.
class Scratch {
 public:
  explicit Scratch(std::size_t n) : size_(n) {
    void* p = ::mmap(nullptr, n, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) throw std::bad_alloc();
    ::madvise(p, n, MADV_HUGEPAGE);
    data_ = static_cast<unsigned char*>(p);
  }
  ~Scratch() { ::munmap(data_, size_); }
  Scratch(const Scratch&) = delete;
  Scratch& operator=(const Scratch&) = delete;
  unsigned char* get() const { return data_; }

 private:
  unsigned char* data_ = nullptr;
  std::size_t size_;
};

enum class Inflated { ok, too_long, corrupt, truncated };

// Every gzip member of `in`, decompressed with libdeflate into `out` (exactly out.size() bytes
// expected); each member's CRC-32 and length are checked. too_long: the file holds more than
// expected (the caller reads it the slow way).
Inflated inflate_members(const unsigned char* in, std::size_t in_size, unsigned char* out, std::size_t out_size) {
  const std::unique_ptr<libdeflate_decompressor, DecompressorFree> d(libdeflate_alloc_decompressor());
  if (!d) throw_internal("libdeflate could not allocate a decompressor");
  std::size_t used = 0, produced = 0;
  while (used < in_size) {
    if (in_size - used < 18 || in[used] != 0x1f || in[used + 1] != 0x8b) break;  // trailing bytes, as zlib
    std::size_t in_n = 0, out_n = 0;
    const auto rc = libdeflate_gzip_decompress_ex(d.get(), in + used, in_size - used, out + produced,
                                                  out_size - produced, &in_n, &out_n);
    if (rc == LIBDEFLATE_INSUFFICIENT_SPACE) return Inflated::too_long;
    if (rc != LIBDEFLATE_SUCCESS) return Inflated::corrupt;
    used += in_n;
    produced += out_n;
  }
  return produced == out_size ? Inflated::ok : Inflated::truncated;
}

std::uint32_t swap32(std::uint32_t v) { return __builtin_bswap32(v); }

template <class Raw>
void convert_block(const unsigned char* raw, std::size_t n, double slope, double inter, VoxelOut out, void* dst,
                   std::size_t offset, bool* out_of_range) {
  // Integers without scaling into a mask or a CT (the common case): integer compares, no doubles.
  if constexpr (std::is_integral_v<Raw> && sizeof(Raw) <= 2) {
    if (slope == 1.0 && inter == 0.0 && out != VoxelOut::f32) {
      bool bad = false;
      for (std::size_t q = 0; q < n; ++q) {
        Raw r;
        std::memcpy(&r, raw + q * sizeof(Raw), sizeof(Raw));
        const int v = int(r);
        if (out == VoxelOut::u8) {
          bad |= v < 0 || v > 255;
          static_cast<std::uint8_t*>(dst)[offset + q] = std::uint8_t(std::clamp(v, 0, 255));
        } else {
          static_cast<std::int16_t*>(dst)[offset + q] = std::int16_t(std::clamp(v, -32768, 32767));
        }
      }
      if (bad) *out_of_range = true;
      return;
    }
  }
  for (std::size_t q = 0; q < n; ++q) {
    Raw r;
    std::memcpy(&r, raw + q * sizeof(Raw), sizeof(Raw));
    const double v = double(r) * slope + inter;
    // NaN converts to no integer: 0 for a CT, out of range for a mask; the float output keeps it.
    const double finite = std::isnan(v) ? 0.0 : v;
    switch (out) {
      case VoxelOut::i16:
        static_cast<std::int16_t*>(dst)[offset + q] = std::int16_t(std::clamp(std::round(finite), -32768.0, 32767.0));
        break;
      case VoxelOut::f32:
        static_cast<float*>(dst)[offset + q] = float(v);
        break;
      case VoxelOut::u8:
        if (!(v >= 0 && v <= 255 && v == std::floor(v))) *out_of_range = true;
        static_cast<std::uint8_t*>(dst)[offset + q] = std::uint8_t(std::clamp(finite, 0.0, 255.0));
        break;
    }
  }
}

// n voxels of NIfTI datatype `datatype` at raw into dst[offset...].
void convert_span(std::int16_t datatype, const unsigned char* raw, std::size_t n, double slope, double inter,
                  VoxelOut out, void* dst, std::size_t offset, bool* out_of_range) {
  switch (datatype) {
    case 2:
      convert_block<std::uint8_t>(raw, n, slope, inter, out, dst, offset, out_of_range);
      break;
    case 256:
      convert_block<std::int8_t>(raw, n, slope, inter, out, dst, offset, out_of_range);
      break;
    case 4:
      convert_block<std::int16_t>(raw, n, slope, inter, out, dst, offset, out_of_range);
      break;
    case 512:
      convert_block<std::uint16_t>(raw, n, slope, inter, out, dst, offset, out_of_range);
      break;
    case 8:
      convert_block<std::int32_t>(raw, n, slope, inter, out, dst, offset, out_of_range);
      break;
    case 768:
      convert_block<std::uint32_t>(raw, n, slope, inter, out, dst, offset, out_of_range);
      break;
    case 16:
      convert_block<float>(raw, n, slope, inter, out, dst, offset, out_of_range);
      break;
    case 64:
      convert_block<double>(raw, n, slope, inter, out, dst, offset, out_of_range);
      break;
  }
}

std::uint16_t swap16(std::uint16_t v) { return __builtin_bswap16(v); }
template <class T>
void swap_in_place(T& v) {
  static_assert(sizeof(T) == 2 || sizeof(T) == 4);
  if constexpr (sizeof(T) == 2) {
    std::uint16_t u;
    std::memcpy(&u, &v, 2);
    u = swap16(u);
    std::memcpy(&v, &u, 2);
  } else {
    std::uint32_t u;
    std::memcpy(&u, &v, 4);
    u = swap32(u);
    std::memcpy(&v, &u, 4);
  }
}

// A big-endian header in host (little-endian) order: every numeric field the reader and the
// validation use.
void swap_header(Nifti1Header& h) {
  swap_in_place(h.sizeof_hdr);
  for (auto& d : h.dim) swap_in_place(d);
  swap_in_place(h.datatype);
  swap_in_place(h.bitpix);
  for (auto& p : h.pixdim) swap_in_place(p);
  for (float* f : {&h.vox_offset, &h.scl_slope, &h.scl_inter, &h.quatern_b, &h.quatern_c, &h.quatern_d, &h.qoffset_x,
                   &h.qoffset_y, &h.qoffset_z})
    swap_in_place(*f);
  for (float* row : {h.srow_x, h.srow_y, h.srow_z})
    for (int c = 0; c < 4; ++c) swap_in_place(row[c]);
  swap_in_place(h.qform_code);
  swap_in_place(h.sform_code);
}

// The voxel count of a NIfTI-1 header's dimensions (a dimension below 1 counts as 1).
std::size_t header_voxels(const Nifti1Header& h) {
  std::size_t voxels = 1;
  for (int d = 1; d <= std::max<int>(1, h.dim[0]) && d < 8; ++d)
    voxels *= std::size_t(std::max<std::int16_t>(1, h.dim[d]));
  return voxels;
}

std::size_t bytes_per_voxel(std::int16_t datatype) {
  switch (datatype) {
    case 2:
    case 256:
      return 1;
    case 4:
    case 512:
      return 2;
    case 8:
    case 768:
    case 16:
      return 4;
    case 64:
      return 8;
    default:
      return 0;
  }
}

// The header of a NIfTI-1 file in host order; `swapped` says the file is big-endian. False when
// it is not NIfTI-1 at all (NIfTI-2: left to ITK); an input error when it is one, but broken.
bool read_header(gzFile f, const std::string& path, Nifti1Header& h, bool& swapped) {
  const int got = gzread(f, &h, sizeof h);
  if (got != int(sizeof h)) {
    int err = 0;
    const char* msg = gzerror(f, &err);
    throw_input("'" + path + "' is not a NIfTI file: " +
                (err != Z_OK && msg
                     ? std::string("its gzip stream is corrupt (") + msg + ")"
                     : "it ends after " + std::to_string(std::max(got, 0)) + " bytes, inside the 348-byte header"));
  }
  swapped = false;
  if (h.sizeof_hdr != 348) {
    if (swap32(std::uint32_t(h.sizeof_hdr)) == 348) {
      swapped = true;
      swap_header(h);
    } else if (h.sizeof_hdr == 540 || swap32(std::uint32_t(h.sizeof_hdr)) == 540) {
      return false;  // NIfTI-2
    } else {
      throw_input("'" + path + "' is not a NIfTI file: sizeof_hdr is " + std::to_string(h.sizeof_hdr) +
                  ", not 348 (NIfTI-1) or 540 (NIfTI-2)");
    }
  }
  return true;
}

}  // namespace

// Long because it checks the header's fields one after another, each with its own message naming
// the field and the file.
void validate_nifti(const std::filesystem::path& path) {
  const std::string name = path.string();
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) throw_input("cannot open '" + name + "'");
  struct Closer {
    gzFile f;
    ~Closer() { gzclose(f); }
  } closer{f};
  Nifti1Header h;
  bool swapped = false;
  if (!read_header(f, name, h, swapped)) return;
  const auto field = [&](const std::string& what) { return "'" + name + "': header field " + what; };
  const std::string fn = path.filename().string();
  const bool pair = fn.size() > 4 && (fn.compare(fn.size() - 4, 4, ".hdr") == 0);
  if (std::memcmp(h.magic, "n+1", 4) != 0 && !(pair && std::memcmp(h.magic, "ni1", 4) == 0)) {
    std::string shown;
    for (char c : h.magic)
      shown += (c >= 32 && c < 127) ? std::string(1, c) : "\\x" + std::to_string(int(static_cast<unsigned char>(c)));
    throw_input(field("magic") + " is '" + shown + "', not 'n+1' (a single-file NIfTI-1 volume)");
  }
  if (h.dim[0] < 1 || h.dim[0] > 7)
    throw_input(field("dim[0]") + " is " + std::to_string(h.dim[0]) + "; 1 to 7 dimensions are allowed");
  double voxels = 1;
  for (int d = 1; d <= h.dim[0]; ++d) {
    if (h.dim[d] < 1)
      throw_input(field("dim[" + std::to_string(d) + "]") + " is " + std::to_string(h.dim[d]) +
                  "; sizes must be at least 1");
    voxels *= double(h.dim[d]);
  }
  const std::size_t bpv = bytes_per_voxel(h.datatype);
  if (bpv == 0)
    throw_input(field("datatype") + " is " + std::to_string(h.datatype) +
                ", not a scalar type lungplan reads (uint8, int8, int16, uint16, int32, uint32, float32, float64)");
  if (h.bitpix != std::int16_t(8 * bpv))
    throw_input(field("bitpix") + " is " + std::to_string(h.bitpix) + " but datatype " + std::to_string(h.datatype) +
                " has " + std::to_string(8 * bpv) + " bits");
  // Spacing in mm (xyzt_units: 1 m, 2 mm, 3 micron; 0 unknown, taken as mm).
  const int unit = h.xyzt_units & 7;
  const double to_mm = unit == 1 ? 1000.0 : unit == 3 ? 0.001 : 1.0;
  for (int d = 1; d <= std::min<int>(3, h.dim[0]); ++d) {
    const double sp = double(h.pixdim[d]) * to_mm;
    if (!std::isfinite(sp) || std::abs(sp) < 1e-3 || std::abs(sp) > 1e3)
      throw_input(field("pixdim[" + std::to_string(d) + "]") + " gives a voxel size of " + std::to_string(sp) +
                  " mm; a finite size from 0.001 to 1000 mm is needed");
  }
  if (h.qform_code > 0) {
    for (const auto& [what, v] : std::initializer_list<std::pair<const char*, float>>{{"quatern_b", h.quatern_b},
                                                                                      {"quatern_c", h.quatern_c},
                                                                                      {"quatern_d", h.quatern_d},
                                                                                      {"qoffset_x", h.qoffset_x},
                                                                                      {"qoffset_y", h.qoffset_y},
                                                                                      {"qoffset_z", h.qoffset_z}})
      if (!std::isfinite(v))
        throw_input(field(what) + " is not a finite number (qform_code " + std::to_string(h.qform_code) + ")");
    const double n2 =
        double(h.quatern_b) * h.quatern_b + double(h.quatern_c) * h.quatern_c + double(h.quatern_d) * h.quatern_d;
    if (n2 > 1.0 + 1e-4)
      throw_input(field("quatern_b/c/d") + " is not a rotation (b^2 + c^2 + d^2 = " + std::to_string(n2) + " > 1)");
  }
  if (h.sform_code > 0) {
    Mat3 a;
    const float* rows[3] = {h.srow_x, h.srow_y, h.srow_z};
    const char* names[3] = {"srow_x", "srow_y", "srow_z"};
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) {
        if (!std::isfinite(rows[r][c]))
          throw_input(field(std::string(names[r]) + "[" + std::to_string(c) + "]") +
                      " is not a finite number (sform_code " + std::to_string(h.sform_code) + ")");
        if (c < 3) a(r, c) = rows[r][c];
      }
    const double scale = a.colwise().norm().prod();
    if (!(std::abs(a.determinant()) > 1e-6 * scale) || scale <= 0)
      throw_input(field("srow_x/y/z") + ": the sform's 3x3 part is not invertible (its axes are parallel or zero)");
  }
  if (pair) return;  // the voxels are in the .img beside it (read by ITK)
  if (!std::isfinite(h.vox_offset) || h.vox_offset < 352 || h.vox_offset != std::floor(h.vox_offset))
    throw_input(field("vox_offset") + " is " + std::to_string(h.vox_offset) +
                "; a single-file NIfTI-1 volume has its voxels at byte 352 or later");
  // The voxel count against the file's size, before anything is allocated: an uncompressed file
  // holds header and voxels; DEFLATE shrinks at most about 1032:1.
  const double need = double(h.vox_offset) + voxels * double(bpv);
  std::error_code ec;
  const double size = double(std::filesystem::file_size(path, ec));
  if (ec) throw_input("cannot read the size of '" + name + "'");
  const bool gz = gzdirect(f) == 0;
  const auto count = [](double x) {  // header counts can exceed any integer type
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.0f", x);
    return std::string(buf);
  };
  if (!gz && need > size)
    throw_input("'" + name + "' is truncated: its header claims " + count(voxels) + " voxels (" + count(need) +
                " bytes with the header) but the file holds " + count(size) + " bytes");
  if (gz && need > 1032.0 * size + 1024.0)
    throw_input("'" + name + "' is truncated or its header is wrong: it claims " + count(voxels) + " voxels (" +
                count(need) + " bytes), more than a gzip file of " + count(size) + " bytes can hold");
  (void)swapped;
}

namespace {

// What read_nifti_voxels has found in the header.
struct VoxelLayout {
  std::int16_t datatype;
  std::size_t offset, bytes_per;
  bool swapped;
  double slope, inter;
};

// The whole gzip file at once through libdeflate (about three times zlib's speed), the voxels
// converted in parallel. False when the file holds more than the header says: the zlib path
// reads it then.
bool read_gzip_whole(const std::filesystem::path& path, const VoxelLayout& l, VoxelOut out, void* buffer,
                     std::size_t count, bool* out_of_range) {
  const MappedFile file(path);
  if (file.size() == 0) return false;
  // Not zero-filled first: every byte is written by the decompression or the result is refused.
  const std::size_t raw_size = l.offset + count * l.bytes_per;
  const Scratch raw(raw_size);
  switch (inflate_members(file.data(), file.size(), raw.get(), raw_size)) {
    case Inflated::too_long:
      return false;
    case Inflated::corrupt:
      throw_input("'" + path.string() + "' is corrupt: its gzip data fails the check (CRC-32, length or deflate data)");
    case Inflated::truncated:
      throw_input("'" + path.string() + "' is truncated or corrupt: its gzip data ends before the " +
                  std::to_string(count * l.bytes_per) + " bytes of voxel data the header promises");
    case Inflated::ok:
      break;
  }
  unsigned char* data = raw.get() + l.offset;
  std::atomic<bool> bad{false};
  parallel_for(0, std::int64_t(count), [&](std::int64_t b, std::int64_t e) {
    const auto first = std::size_t(b), n = std::size_t(e - b);
    if (l.swapped && l.bytes_per > 1)
      for (std::size_t q = first; q < first + n; ++q)
        std::reverse(data + q * l.bytes_per, data + (q + 1) * l.bytes_per);
    bool local = false;
    convert_span(l.datatype, data + first * l.bytes_per, n, l.slope, l.inter, out, buffer, first, &local);
    if (local) bad = true;
  });
  if (out_of_range) *out_of_range = bad;
  return true;
}

}  // namespace

// Long because the whole-file path (libdeflate) and the streaming one (zlib, for what it cannot
// take) share the header's checks and the conversion, and the stream is read to its end for its CRC.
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
  bool swapped = false;
  if (!read_header(f, path.string(), h, swapped)) return false;  // NIfTI-2: ITK
  if (std::memcmp(h.magic, "n+1", 4) != 0) return false;         // a .hdr/.img pair: ITK
  if (header_voxels(h) != count) return false;
  const std::size_t bytes_per = bytes_per_voxel(h.datatype);
  if (bytes_per == 0) return false;
  if (!std::isfinite(h.vox_offset) || h.vox_offset < 352)
    throw_input("'" + path.string() + "': header field vox_offset is " + std::to_string(h.vox_offset) +
                ", before the end of the header (352)");
  const double slope = (h.scl_slope != 0 && std::isfinite(h.scl_slope)) ? h.scl_slope : 1.0;
  const double inter = (h.scl_slope != 0 && std::isfinite(h.scl_inter)) ? h.scl_inter : 0.0;
  // Skip extensions up to the data.
  const auto offset = std::size_t(h.vox_offset);
  if (gzdirect(f) == 0 &&
      read_gzip_whole(path, {h.datatype, offset, bytes_per, swapped, slope, inter}, out, buffer, count, out_of_range))
    return true;
  std::vector<unsigned char> skip(offset > sizeof h ? offset - sizeof h : 0);
  if (!skip.empty() && gzread(f, skip.data(), unsigned(skip.size())) != int(skip.size()))
    throw_input("'" + path.string() + "' is truncated: it ends inside its header extensions");
  bool bad = false;
  constexpr std::size_t kBlock = std::size_t(4) << 20;
  std::vector<unsigned char> raw(std::max<std::size_t>(std::min(kBlock, count), 4096) * bytes_per);
  for (std::size_t done = 0; done < count;) {
    const std::size_t n = std::min(kBlock, count - done);
    const int got = gzread(f, raw.data(), unsigned(n * bytes_per));
    if (got < 0 || std::size_t(got) != n * bytes_per) {
      int err = 0;
      const char* msg = gzerror(f, &err);
      throw_input("'" + path.string() + "' is truncated or corrupt: voxel data ends after " +
                  std::to_string(done * bytes_per + std::size_t(std::max(got, 0))) + " of " +
                  std::to_string(count * bytes_per) + " bytes" +
                  (err != Z_OK && msg ? std::string(" (") + msg + ")" : ""));
    }
    if (swapped && bytes_per > 1) {
      for (std::size_t q = 0; q < n; ++q) std::reverse(raw.data() + q * bytes_per, raw.data() + (q + 1) * bytes_per);
    }
    convert_span(h.datatype, raw.data(), n, slope, inter, out, buffer, done, &bad);
    done += n;
  }
  // Read on to the end, so that zlib checks every gzip member's CRC-32 and length: a flipped
  // byte or a wrong trailer is an input error, not a silently different mask.
  for (;;) {
    const int got = gzread(f, raw.data(), unsigned(std::min<std::size_t>(raw.size(), 1 << 20)));
    if (got > 0) continue;
    int err = 0;
    const char* msg = gzerror(f, &err);
    if (got < 0 || (err != Z_OK && err != Z_BUF_ERROR))
      throw_input("'" + path.string() + "' is corrupt: its gzip data fails the check (" +
                  (msg ? msg : "unknown zlib error") + ")");
    break;
  }
  if (out_of_range) *out_of_range = bad;
  return true;
}

namespace {

constexpr std::int32_t kCommentCode = 6;  // NIFTI_ECODE_COMMENT

// The header, the extender and, with a comment, one extension (size and code, then the text,
// zero-padded to a multiple of 16 bytes as NIfTI-1 asks).
std::vector<unsigned char> header_bytes(const Grid& grid, NiftiType type, const std::string& comment) {
  Nifti1Header header = make_header(grid, type);
  std::size_t esize = 0;
  if (!comment.empty()) esize = (8 + comment.size() + 1 + 15) / 16 * 16;
  header.vox_offset = float(352 + esize);
  std::vector<unsigned char> head(352 + esize, 0);
  std::memcpy(head.data(), &header, sizeof header);
  if (esize > 0) {
    head[348] = 1;  // the extender: extensions follow
    const auto size = std::int32_t(esize);
    std::memcpy(head.data() + 352, &size, 4);
    std::memcpy(head.data() + 356, &kCommentCode, 4);
    std::memcpy(head.data() + 360, comment.data(), comment.size());
  }
  return head;
}

}  // namespace

std::optional<MappedVoxels> map_nifti_f32(const std::filesystem::path& path, std::size_t count) {
  auto file = std::make_shared<MappedFile>(path);
  if (file->size() < sizeof(Nifti1Header)) return std::nullopt;
  Nifti1Header h;
  std::memcpy(&h, file->data(), sizeof h);
  if (h.sizeof_hdr != 348 || std::memcmp(h.magic, "n+1", 4) != 0 || h.datatype != 16 || h.bitpix != 32)
    return std::nullopt;
  const bool scaled = h.scl_slope != 0 && (h.scl_slope != 1 || h.scl_inter != 0);
  if (header_voxels(h) != count || scaled || !std::isfinite(h.vox_offset) || h.vox_offset < 352) return std::nullopt;
  const auto offset = std::size_t(h.vox_offset);
  if (offset % alignof(float) != 0 || file->size() < offset + count * sizeof(float)) return std::nullopt;
  const auto* data = reinterpret_cast<const float*>(file->data() + offset);
  return MappedVoxels{data, std::shared_ptr<const void>(file, data)};
}

std::optional<std::string> read_nifti_comment(const std::filesystem::path& path) {
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) return std::nullopt;
  struct Closer {
    gzFile f;
    ~Closer() { gzclose(f); }
  } closer{f};
  Nifti1Header h;
  bool swapped = false;
  if (!read_header(f, path.string(), h, swapped) || std::memcmp(h.magic, "n+1", 4) != 0) return std::nullopt;
  if (!std::isfinite(h.vox_offset) || h.vox_offset <= 352 || h.vox_offset > float(1 << 24)) return std::nullopt;
  std::vector<unsigned char> ext(std::size_t(h.vox_offset) - sizeof h);
  if (gzread(f, ext.data(), unsigned(ext.size())) != int(ext.size()) || ext[0] == 0) return std::nullopt;
  for (std::size_t at = 4; at + 8 <= ext.size();) {
    std::int32_t size = 0, code = 0;
    std::memcpy(&size, ext.data() + at, 4);
    std::memcpy(&code, ext.data() + at + 4, 4);
    if (swapped) swap_in_place(size), swap_in_place(code);
    if (size < 8 || at + std::size_t(size) > ext.size()) return std::nullopt;
    if (code == kCommentCode) {
      const auto* text = reinterpret_cast<const char*>(ext.data() + at + 8);
      std::size_t n = 0;
      while (n < std::size_t(size) - 8 && text[n] != 0) ++n;
      return std::string(text, n);
    }
    at += std::size_t(size);
  }
  return std::nullopt;
}

void write_nifti(const std::filesystem::path& path, const Grid& grid, NiftiType type, const void* data,
                 const std::string& comment) {
  const std::vector<unsigned char> head = header_bytes(grid, type, comment);
  const std::size_t bytes = grid.voxel_count() * bytes_per_voxel(std::int16_t(type));
  std::ofstream out(path, std::ios::binary);
  if (!out) throw_input("cannot write '" + path.string() + "'");
  const std::string name = path.filename().string();
  const bool gz = name.size() > 3 && name.compare(name.size() - 3, 3, ".gz") == 0;
  const auto* src = static_cast<const unsigned char*>(data);
  if (!gz) {
    out.write(reinterpret_cast<const char*>(head.data()), std::streamsize(head.size()));
    out.write(reinterpret_cast<const char*>(src), std::streamsize(bytes));
  } else {
    constexpr std::size_t kChunk = std::size_t(8) << 20;
    const std::size_t chunks = (bytes + kChunk - 1) / kChunk;
    std::vector<Member> parts(chunks + 1);
    parts[0] = gzip_member(head.data(), head.size());
    parallel_for(0, std::int64_t(chunks), [&](std::int64_t b, std::int64_t e) {
      for (std::int64_t c = b; c < e; ++c) {
        const std::size_t off = std::size_t(c) * kChunk;
        parts[std::size_t(c) + 1] = gzip_member(src + off, std::min(kChunk, bytes - off));
      }
    });
    for (const auto& p : parts) out.write(reinterpret_cast<const char*>(p.bytes.get()), std::streamsize(p.size));
  }
  out.flush();
  if (!out) throw_write_failed(path.string(), errno);
}

}  // namespace lungplan::io
