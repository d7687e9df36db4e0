// The NIfTI reader: any bytes, as .nii and as .nii.gz, through the header check and (when the
// header passes and claims at most a million voxels) the voxel reader. Input errors are the
// expected outcome; anything else (a crash, a sanitizer report, another exception) is a bug.
#include <vector>

#include "core/error.hpp"
#include "core/nifti.hpp"
#include "fuzz/common.hpp"

namespace {

void read(const std::filesystem::path& path) {
  try {
    lungplan::io::validate_nifti(path);
    // The voxel count the reader expects: from the header's dims, as the caller (ITK) would give it.
    std::ifstream in(path, std::ios::binary);
    std::int16_t dim[8] = {};
    in.seekg(40);
    in.read(reinterpret_cast<char*>(dim), sizeof dim);
    std::size_t count = 1;
    for (int d = 1; d <= 3; ++d) count *= std::size_t(dim[d] > 0 ? dim[d] : 1);
    if (count > 1'000'000) return;
    std::vector<float> out(count);
    bool out_of_range = false;
    lungplan::io::read_nifti_voxels(path, lungplan::io::VoxelOut::f32, out.data(), count, &out_of_range);
    std::vector<std::uint8_t> mask(count);
    lungplan::io::read_nifti_voxels(path, lungplan::io::VoxelOut::u8, mask.data(), count, &out_of_range);
  } catch (const lungplan::Error& e) {
    if (e.code() != lungplan::ExitCode::input) throw;
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  read(lungplan::fuzz::input_file("in.nii", data, size));
  read(lungplan::fuzz::input_file("in.nii.gz", data, size));
  return 0;
}
