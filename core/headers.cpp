#include "core/headers.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "core/error.hpp"

namespace lungplan::io {

namespace stdfs = std::filesystem;

namespace {

// Headers are read up to this many bytes: enough for any real header with its comments.
constexpr std::size_t kMaxHeaderBytes = 1 << 20;
// DEFLATE (gzip, zlib) expands at most about 1032 times.
constexpr double kMaxDeflateRatio = 1032.0;

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && std::equal(suffix.rbegin(), suffix.rend(), s.rbegin(), [](char a, char b) {
           return std::tolower(static_cast<unsigned char>(a)) == std::tolower(static_cast<unsigned char>(b));
         });
}

std::string trim(std::string s) {
  const auto space = [](unsigned char c) { return std::isspace(c) != 0; };
  while (!s.empty() && space(static_cast<unsigned char>(s.back()))) s.pop_back();
  std::size_t i = 0;
  while (i < s.size() && space(static_cast<unsigned char>(s[i]))) ++i;
  return s.substr(i);
}

std::string lower(std::string s) {
  for (auto& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string count(double x) {  // header counts can exceed any integer type
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.0f", x);
  return buf;
}

double file_bytes(const stdfs::path& p, const std::string& shown) {
  std::error_code ec;
  const auto n = stdfs::file_size(p, ec);
  if (ec) throw_input("'" + shown + "': cannot read its size (" + ec.message() + ")");
  return double(n);
}

// The header's lines (without their line ends) up to the first empty line (NRRD) or up to and
// including the line whose key is `last_key` (MetaImage), and the bytes they take.
struct Header {
  std::vector<std::string> lines;
  std::size_t bytes = 0;
  bool complete = false;
};

Header read_header_lines(const stdfs::path& path, const std::string& last_key) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw_input("cannot open '" + path.string() + "'");
  Header h;
  std::string line;
  while (h.bytes < kMaxHeaderBytes && std::getline(in, line)) {
    h.bytes += line.size() + (in.eof() ? 0 : 1);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (last_key.empty() && line.empty()) {
      h.complete = true;
      return h;
    }
    h.lines.push_back(line);
    if (!last_key.empty()) {
      const auto eq = line.find('=');
      if (eq != std::string::npos && lower(trim(line.substr(0, eq))) == lower(last_key)) {
        h.complete = true;
        return h;
      }
    }
  }
  return h;
}

// A data size check: `need` bytes of voxels against `have` bytes of stored data in `where`.
void check_size(const std::string& file, const std::string& where, const std::string& encoding, double voxels,
                double bytes_per, double have) {
  const double need = voxels * bytes_per;
  const std::string claim =
      "its header claims " + count(voxels) + " voxels of " + count(bytes_per) + " byte(s) (" + count(need) + " bytes)";
  if (encoding == "raw" && have < need)
    throw_input("'" + file + "' is truncated: " + claim + " but " + where + " holds " + count(have) +
                " bytes of voxel data");
  if (encoding == "deflate" && need > kMaxDeflateRatio * have + 1024.0)
    throw_input("'" + file + "' is truncated or its header is wrong: " + claim + ", more than the " + count(have) +
                " compressed bytes in " + where + " can hold");
  // Text: at least one digit and one separator a voxel (the last separator aside).
  if (encoding == "text" && have < 2 * voxels - 1)
    throw_input("'" + file + "' is truncated: " + claim + " but " + where + " holds only " + count(have) +
                " characters of voxel values");
  if (encoding == "hex" && have < 2 * need)
    throw_input("'" + file + "' is truncated: " + claim + " but " + where + " holds only " + count(have) +
                " hex digits");
}

// The bytes of one NRRD type ("short", "unsigned char", "float", ...); 0 when unknown.
double nrrd_type_bytes(const std::string& type) {
  static const std::map<std::string, double> types = {{"signed char", 1},
                                                      {"int8", 1},
                                                      {"int8_t", 1},
                                                      {"uchar", 1},
                                                      {"unsigned char", 1},
                                                      {"uint8", 1},
                                                      {"uint8_t", 1},
                                                      {"short", 2},
                                                      {"short int", 2},
                                                      {"signed short", 2},
                                                      {"signed short int", 2},
                                                      {"int16", 2},
                                                      {"int16_t", 2},
                                                      {"ushort", 2},
                                                      {"unsigned short", 2},
                                                      {"unsigned short int", 2},
                                                      {"uint16", 2},
                                                      {"uint16_t", 2},
                                                      {"int", 4},
                                                      {"signed int", 4},
                                                      {"int32", 4},
                                                      {"int32_t", 4},
                                                      {"uint", 4},
                                                      {"unsigned int", 4},
                                                      {"uint32", 4},
                                                      {"uint32_t", 4},
                                                      {"longlong", 8},
                                                      {"long long", 8},
                                                      {"long long int", 8},
                                                      {"signed long long", 8},
                                                      {"signed long long int", 8},
                                                      {"int64", 8},
                                                      {"int64_t", 8},
                                                      {"ulonglong", 8},
                                                      {"unsigned long long", 8},
                                                      {"unsigned long long int", 8},
                                                      {"uint64", 8},
                                                      {"uint64_t", 8},
                                                      {"float", 4},
                                                      {"double", 8}};
  const auto it = types.find(type);
  return it == types.end() ? 0 : it->second;
}

// The product of whitespace-separated sizes; an input error naming the field when one is not a
// positive whole number.
double product_of_sizes(const std::string& file, const std::string& field, const std::string& text) {
  std::istringstream in(text);
  double voxels = 1;
  int n = 0;
  for (std::string item; in >> item; ++n) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (end == item.c_str() || *end != 0 || !(v >= 1) || v != std::floor(v))
      throw_input("'" + file + "': header field '" + field + "' has '" + item +
                  "'; sizes must be whole numbers of 1 or more");
    voxels *= v;
  }
  if (n == 0) throw_input("'" + file + "': header field '" + field + "' is empty");
  return voxels;
}

// A header's detached data file (NRRD's `data file`, MetaImage's ElementDataFile), relative to the
// header's folder, which must be a regular file; nullopt for a list of files or a printf pattern,
// several files that ITK reads in turn and whose sizes are not checked here.
std::optional<stdfs::path> detached_data(const stdfs::path& path, const std::string& file,
                                         const std::string& data_file) {
  if (lower(data_file).rfind("list", 0) == 0 || data_file.find('%') != std::string::npos) return std::nullopt;
  stdfs::path data = data_file;
  if (data.is_relative()) data = path.parent_path() / data;
  std::error_code ec;
  if (!stdfs::is_regular_file(data, ec))
    throw_input("'" + file + "': its data file '" + data.string() + "' does not exist or is not a regular file");
  return data;
}

}  // namespace

bool is_nrrd_name(const stdfs::path& path) {
  const std::string n = path.filename().string();
  return ends_with(n, ".nrrd") || ends_with(n, ".nhdr");
}

bool is_metaimage_name(const stdfs::path& path) {
  const std::string n = path.filename().string();
  return ends_with(n, ".mha") || ends_with(n, ".mhd");
}

void validate_nrrd(const stdfs::path& path) {
  const std::string file = path.string();
  const Header h = read_header_lines(path, "");
  if (h.lines.empty() || h.lines.front().rfind("NRRD", 0) != 0)
    throw_input("'" + file + "' is not a NRRD file (it does not start with 'NRRD000N')");
  std::map<std::string, std::string> fields;
  for (std::size_t i = 1; i < h.lines.size(); ++i) {
    const std::string& line = h.lines[i];
    if (line.empty() || line.front() == '#') continue;
    const auto colon = line.find(": "), pair = line.find(":=");
    if (colon == std::string::npos || (pair != std::string::npos && pair < colon)) continue;  // key:=value aside
    fields[lower(trim(line.substr(0, colon)))] = trim(line.substr(colon + 2));
  }
  const auto field = [&](const std::string& key) {
    const auto it = fields.find(key);
    return it == fields.end() ? std::string() : it->second;
  };
  std::string data_file = field("data file");
  if (data_file.empty()) data_file = field("datafile");
  if (!h.complete && data_file.empty())
    throw_input("'" + file + "': the NRRD header has no end (no empty line within " + count(kMaxHeaderBytes) +
                " bytes) and names no data file");
  const std::string sizes = field("sizes");
  if (sizes.empty()) throw_input("'" + file + "': the NRRD header has no 'sizes' field");
  const double voxels = product_of_sizes(file, "sizes", sizes);
  const std::string type = lower(field("type"));
  const double bytes_per = type == "block" ? 0 : nrrd_type_bytes(type);
  if (bytes_per == 0)
    throw_input("'" + file + "': NRRD type '" + field("type") + "' is not a scalar type lungplan reads");
  const std::string enc = lower(field("encoding"));
  std::string encoding;
  if (enc == "raw")
    encoding = "raw";
  else if (enc == "gzip" || enc == "gz")
    encoding = "deflate";
  else if (enc == "txt" || enc == "text" || enc == "ascii")
    encoding = "text";
  else if (enc == "hex")
    encoding = "hex";
  else if (enc == "bzip2" || enc == "bz2")
    throw_input("'" + file + "': NRRD encoding 'bzip2' is not read by lungplan; save it raw or gzip");
  else
    throw_input("'" + file + "': NRRD encoding '" + field("encoding") + "' is not one of raw, gzip, text, hex");
  double skip = 0;
  if (const std::string bs = field("byte skip"); !bs.empty()) skip = std::max(0.0, std::strtod(bs.c_str(), nullptr));
  if (data_file.empty()) {
    check_size(file, "the file", encoding, voxels, bytes_per, file_bytes(path, file) - double(h.bytes) - skip);
    return;
  }
  const auto data = detached_data(path, file, data_file);
  if (!data) return;
  check_size(file, "its data file '" + data->string() + "'", encoding, voxels, bytes_per,
             file_bytes(*data, data->string()) - skip);
}

void validate_metaimage(const stdfs::path& path) {
  const std::string file = path.string();
  const Header h = read_header_lines(path, "ElementDataFile");
  std::map<std::string, std::string> fields;
  for (const auto& line : h.lines) {
    const auto eq = line.find('=');
    if (eq == std::string::npos) continue;
    fields[lower(trim(line.substr(0, eq)))] = trim(line.substr(eq + 1));
  }
  const auto field = [&](const std::string& key) {
    const auto it = fields.find(key);
    return it == fields.end() ? std::string() : it->second;
  };
  if (!h.complete) throw_input("'" + file + "': the MetaImage header has no 'ElementDataFile' line");
  const std::string dims = field("dimsize");
  if (dims.empty()) throw_input("'" + file + "': the MetaImage header has no 'DimSize' field");
  double voxels = product_of_sizes(file, "DimSize", dims);
  if (const std::string ch = field("elementnumberofchannels"); !ch.empty())
    voxels *= product_of_sizes(file, "ElementNumberOfChannels", ch);
  static const std::map<std::string, double> types = {{"met_char", 1},       {"met_uchar", 1}, {"met_short", 2},
                                                      {"met_ushort", 2},     {"met_int", 4},   {"met_uint", 4},
                                                      {"met_long", 4},       {"met_ulong", 4}, {"met_long_long", 8},
                                                      {"met_ulong_long", 8}, {"met_float", 4}, {"met_double", 8}};
  const auto type = types.find(lower(field("elementtype")));
  if (type == types.end())
    throw_input("'" + file + "': MetaImage ElementType '" + field("elementtype") +
                "' is not a scalar type lungplan reads");
  const bool compressed = lower(field("compresseddata")) == "true";
  const std::string encoding = compressed ? "deflate" : "raw";
  const std::string data_file = field("elementdatafile");
  double have = 0;
  std::string where = "the file";
  if (lower(data_file) == "local") {
    have = file_bytes(path, file) - double(h.bytes);
  } else {
    const auto data = detached_data(path, file, data_file);
    if (!data) return;
    have = file_bytes(*data, data->string());
    where = "its data file '" + data->string() + "'";
    if (const std::string hs = field("headersize"); !hs.empty() && std::strtod(hs.c_str(), nullptr) > 0)
      have -= std::strtod(hs.c_str(), nullptr);
  }
  if (compressed)
    if (const std::string cs = field("compresseddatasize"); !cs.empty() && std::strtod(cs.c_str(), nullptr) > have)
      throw_input("'" + file + "' is truncated: its header says " + cs + " compressed bytes but " + where + " holds " +
                  count(have));
  check_size(file, where, encoding, voxels, type->second, have);
}

}  // namespace lungplan::io
