#pragma once
// The data a NRRD or MetaImage header promises, checked against the file before ITK reads it (and
// before anything is allocated from it): a header that claims more voxels than its file (or the
// detached data file it names) can hold is an input error naming the file and both sizes, whether
// the data are raw (the exact size), gzip or zlib (at most about 1032:1) or text. NIfTI has its own
// check in core/nifti.cpp.
#include <filesystem>

namespace lungplan::io {

// Whether the name is one of these formats (.nrrd, .nhdr; .mha, .mhd).
bool is_nrrd_name(const std::filesystem::path& path);
bool is_metaimage_name(const std::filesystem::path& path);

// Input errors (exit 3) for a header that cannot be parsed or whose data cannot fit.
void validate_nrrd(const std::filesystem::path& path);
void validate_metaimage(const std::filesystem::path& path);

}  // namespace lungplan::io
