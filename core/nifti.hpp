#pragma once
// A NIfTI-1 reader and writer for the pipeline's own artifacts. ITK reads every format; this
// reads and writes .nii and .nii.gz faster than ITK can. Writing, the gzip stream is compressed
// in parallel 8 MB chunks with libdeflate (each a gzip member; concatenated members are one valid
// gzip file, as zlib, ITK, nibabel and Slicer read them). Reading, a .nii.gz file is mapped and
// decompressed whole with libdeflate, and its voxels converted in parallel. Geometry goes into
// both qform and sform (RAS, as NIfTI defines it).
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include "core/grid.hpp"

namespace lungplan::io {

enum class NiftiType : std::int16_t { u8 = 2, i16 = 4, f32 = 16 };

enum class VoxelOut { u8, i16, f32 };

// Reads the voxels of a .nii or .nii.gz file (geometry comes from ITK's reading of the same
// header), converted to `out` with scl_slope/scl_inter applied, little- or big-endian. Unlike
// ITK's reader, a file whose voxel data ends early, or whose gzip CRC-32 or length fails, is an
// input error. A .nii.gz file holds one decompressed copy of its bytes while it is read. Returns false when the file is
// not a NIfTI-1 file of a common voxel type, so the caller can fall back to ITK. Masks (u8): values outside the
// integers 0..255 set *out_of_range.
bool read_nifti_voxels(const std::filesystem::path& path, VoxelOut out, void* buffer, std::size_t count,
                       bool* out_of_range);

// Checks a NIfTI-1 header before anything reads or allocates from it (ITK aborts on some broken
// ones): magic, dimensions, datatype and bitpix, finite spacing from 0.001 to 1000 mm, finite
// qform and sform with an invertible sform, vox_offset at 352 or later, and a voxel count the
// file's size can hold. An input error naming the file and the field; NIfTI-2 files pass.
void validate_nifti(const std::filesystem::path& path);

// Writes `data` (voxel_count elements of `type`) to `path` (.nii or .nii.gz), not atomically.
// A non-empty `comment` goes into a header extension of code 6 (NIFTI_ECODE_COMMENT: text), which
// nibabel, ITK and 3D Slicer read past.
void write_nifti(const std::filesystem::path& path, const Grid& grid, NiftiType type, const void* data,
                 const std::string& comment = {});

// The voxels of an uncompressed, little-endian NIfTI-1 file of `count` float32 voxels without
// scaling (what write_nifti makes of a .nii), mapped read-only: the page cache's bytes, not a
// copy; `owner` keeps them mapped. Nullopt for any other file.
struct MappedVoxels {
  const float* data = nullptr;
  std::shared_ptr<const void> owner;
};
std::optional<MappedVoxels> map_nifti_f32(const std::filesystem::path& path, std::size_t count);

// The text of the first comment extension (code 6) of a NIfTI-1 file, if it has one.
std::optional<std::string> read_nifti_comment(const std::filesystem::path& path);

}  // namespace lungplan::io
