// The DICOM folder reader: the input is a series of up to eight files, split at a separator line
// ("\n--lungplan-dicom-file--\n"), written into a folder of their own; the folder is listed (GDCM's
// scanner of the headers: series, geometry, the checks of every slice) and, when a CT series is
// chosen, read (ITK's GDCM reader of the voxels). The seed corpus is a small series of the
// phantom's CT (tests/oracles/write_dicom.py), so the mutations are of real files. Input errors are
// the expected outcome; anything else (a crash, a sanitizer report, another exception) is a bug.
#include <filesystem>
#include <string_view>
#include <vector>

#include "core/dicom.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "fuzz/common.hpp"

namespace {

constexpr std::string_view kSeparator = "\n--lungplan-dicom-file--\n";
constexpr std::size_t kMaxFiles = 8;

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view all(reinterpret_cast<const char*>(data), size);
  std::vector<std::string_view> parts;
  for (std::size_t at = 0; parts.size() < kMaxFiles;) {
    const std::size_t next = all.find(kSeparator, at);
    parts.push_back(all.substr(at, next == std::string_view::npos ? std::string_view::npos : next - at));
    if (next == std::string_view::npos) break;
    at = next + kSeparator.size();
  }
  const std::filesystem::path dir = lungplan::fuzz::work_dir() / "series";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  for (std::size_t i = 0; i < parts.size(); ++i) {
    std::ofstream out(dir / ("slice-" + std::to_string(i) + ".dcm"), std::ios::binary);
    out.write(parts[i].data(), std::streamsize(parts[i].size()));
  }
  try {
    const lungplan::io::DicomFolder folder = lungplan::io::scan_dicom_folder(dir);
    (void)folder.table();
    lungplan::io::CtInfo info;
    (void)lungplan::io::read_ct(dir, &info, {});
  } catch (const lungplan::Error& e) {
    if (e.code() != lungplan::ExitCode::input) throw;
  }
  return 0;
}
