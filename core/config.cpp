#include "core/config.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <sstream>

#include "core/error.hpp"

namespace lungplan::config {

namespace stdfs = std::filesystem;

std::string kind_name(Kind kind) {
  switch (kind) {
    case Kind::boolean:
      return "bool";
    case Kind::integer:
      return "integer";
    case Kind::real:
      return "real";
    case Kind::string:
      return "string";
    case Kind::path:
      return "path";
    case Kind::choice:
      return "choice";
    case Kind::vec3:
      return "[x, y, z]";
    case Kind::vec3_list:
      return "list of [x, y, z]";
    case Kind::automatic:
      break;
  }
  return "?";
}

namespace {

std::string number_text(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

std::string default_text(const Spec& spec) {
  const json& d = spec.default_value;
  if (d.is_null()) return "none";
  if (d.is_string()) return d.get<std::string>().empty() ? "\"\"" : d.get<std::string>();
  return d.dump();
}

std::string range_text(const Spec& spec) {
  if (spec.kind == Kind::choice) {
    std::string out;
    for (const auto& c : spec.choices) out += (out.empty() ? "" : "|") + c;
    return out;
  }
  if (!spec.min && !spec.max) return "";
  const std::string lo = spec.min ? number_text(*spec.min) : "-inf";
  const std::string hi = spec.max ? number_text(*spec.max) : "inf";
  return "[" + lo + ", " + hi + "]";
}

// What a value of this spec must look like, for error messages.
std::string accepted(const Spec& spec) {
  std::string what;
  switch (spec.kind) {
    case Kind::boolean:
      what = "true or false";
      break;
    case Kind::integer:
      what = "an integer";
      break;
    case Kind::real:
      what = "a number";
      break;
    case Kind::string:
      what = "a string";
      break;
    case Kind::path:
      what = "a file or folder path";
      break;
    case Kind::choice:
      what = "one of " + range_text(spec);
      break;
    case Kind::vec3:
      what = "three numbers [x, y, z]";
      break;
    case Kind::vec3_list:
      what = "a list of [x, y, z] points";
      break;
    case Kind::automatic:
      break;
  }
  if ((spec.kind == Kind::integer || spec.kind == Kind::real) && (spec.min || spec.max))
    what += " in " + range_text(spec);
  if (!spec.unit.empty() && (spec.kind == Kind::integer || spec.kind == Kind::real || spec.kind == Kind::vec3))
    what += " (" + spec.unit + ")";
  return what;
}

[[noreturn]] void bad(const Spec& spec, const std::string& where, const std::string& got) {
  throw_usage(where + ": expected " + accepted(spec) + ", got " + got);
}

std::string scalar_text(const YAML::Node& n) {
  if (n.IsScalar()) return "'" + n.Scalar() + "'";
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a mapping";
  return "nothing";
}

bool parse_real(const std::string& s, double& out) {
  if (s.empty()) return false;
  char* end = nullptr;
  out = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size() && std::isfinite(out);
}

double real_of(const Spec& spec, const YAML::Node& n, const std::string& where) {
  double v = 0;
  if (!n.IsScalar() || !parse_real(n.Scalar(), v)) bad(spec, where, scalar_text(n));
  return v;
}

void check_range(const Spec& spec, double v, const std::string& where, const std::string& text) {
  if ((spec.min && v < *spec.min) || (spec.max && v > *spec.max)) bad(spec, where, text);
}

json vec3_of(const Spec& spec, const YAML::Node& n, const std::string& where) {
  std::vector<YAML::Node> items;
  if (n.IsSequence()) {
    for (const auto& item : n) items.push_back(item);
  } else if (n.IsScalar()) {  // "x,y,z" from a command line
    std::stringstream ss(n.Scalar());
    std::string part;
    while (std::getline(ss, part, ',')) items.emplace_back(part);
  }
  if (items.size() != 3) bad(spec, where, scalar_text(n));
  json out = json::array();
  for (const auto& item : items) {
    double v = 0;
    if (!item.IsScalar() || !parse_real(item.Scalar(), v)) bad(spec, where, scalar_text(n));
    out.push_back(v);
  }
  return out;
}

}  // namespace

std::string describe(const Spec& spec) {
  std::string out = kind_name(spec.kind);
  if (!spec.unit.empty()) out += ", " + spec.unit;
  out += ", default " + default_text(spec);
  const std::string range = range_text(spec);
  if (!range.empty()) out += (spec.kind == Kind::choice ? ", one of " : ", range ") + range;
  return out;
}

json convert(const Spec& spec, const YAML::Node& n, const std::string& where, const stdfs::path& base_dir) {
  if (spec.nullable && (n.IsNull() || (n.IsScalar() && (n.Scalar() == "~" || n.Scalar() == "null")))) return nullptr;
  switch (spec.kind) {
    case Kind::boolean: {
      if (!n.IsScalar()) bad(spec, where, scalar_text(n));
      std::string s = n.Scalar();
      std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return char(std::tolower(c)); });
      if (s == "true" || s == "yes" || s == "on") return true;
      if (s == "false" || s == "no" || s == "off") return false;
      bad(spec, where, scalar_text(n));
    }
    case Kind::integer: {
      if (!n.IsScalar()) bad(spec, where, scalar_text(n));
      const std::string& s = n.Scalar();
      long long v = 0;
      const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
      if (ec != std::errc() || ptr != s.data() + s.size()) bad(spec, where, scalar_text(n));
      check_range(spec, double(v), where, scalar_text(n));
      return v;
    }
    case Kind::real: {
      const double v = real_of(spec, n, where);
      check_range(spec, v, where, scalar_text(n));
      return v;
    }
    case Kind::string:
      if (!n.IsScalar()) bad(spec, where, scalar_text(n));
      return n.Scalar();
    case Kind::path: {
      if (!n.IsScalar() || n.Scalar().empty()) bad(spec, where, scalar_text(n));
      stdfs::path p(n.Scalar());
      if (p.is_relative()) p = base_dir / p;
      return p.lexically_normal().string();
    }
    case Kind::choice: {
      if (!n.IsScalar()) bad(spec, where, scalar_text(n));
      if (std::find(spec.choices.begin(), spec.choices.end(), n.Scalar()) == spec.choices.end()) {
        const std::string near = did_you_mean(n.Scalar(), spec.choices);
        throw_usage(where + ": expected " + accepted(spec) + ", got " + scalar_text(n) +
                    (near.empty() ? "" : "; did you mean '" + near + "'?"));
      }
      return n.Scalar();
    }
    case Kind::vec3:
      return vec3_of(spec, n, where);
    case Kind::vec3_list: {
      if (!n.IsSequence()) bad(spec, where, scalar_text(n));
      json out = json::array();
      std::size_t i = 0;
      for (const auto& item : n) out.push_back(vec3_of(spec, item, where + "[" + std::to_string(i++) + "]"));
      return out;
    }
    case Kind::automatic:
      break;
  }
  throw std::logic_error("unhandled parameter kind");
}

std::string did_you_mean(std::string_view wrong, const std::vector<std::string>& candidates) {
  auto distance = [](std::string_view a, std::string_view b) {
    std::vector<std::size_t> prev(b.size() + 1), cur(b.size() + 1);
    for (std::size_t j = 0; j <= b.size(); ++j) prev[j] = j;
    for (std::size_t i = 1; i <= a.size(); ++i) {
      cur[0] = i;
      for (std::size_t j = 1; j <= b.size(); ++j)
        cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
      std::swap(prev, cur);
    }
    return prev[b.size()];
  };
  auto last = [](std::string_view s) {
    const auto dot = s.rfind('.');
    return dot == std::string_view::npos ? s : s.substr(dot + 1);
  };
  std::string best;
  std::size_t best_d = std::max<std::size_t>(2, wrong.size() / 4) + 1;
  for (const auto& c : candidates) {
    const std::size_t d = distance(wrong, c);
    if (d < best_d) best_d = d, best = c;
  }
  if (best.empty()) {  // the right name in the wrong section
    for (const auto& c : candidates)
      if (last(c) == last(wrong)) return c;
  }
  return best;
}

const Spec* SpecTable::find(std::string_view key) const {
  for (const auto& s : specs_)
    if (s.key == key) return &s;
  return nullptr;
}

bool SpecTable::is_section(std::string_view key) const {
  for (const auto& s : specs_)
    if (s.key.size() > key.size() && s.key.compare(0, key.size(), key) == 0 && s.key[key.size()] == '.') return true;
  return false;
}

std::vector<std::string> SpecTable::all_names() const {
  std::set<std::string> names;
  for (const auto& s : specs_) {
    names.insert(s.key);
    for (std::size_t dot = s.key.find('.'); dot != std::string::npos; dot = s.key.find('.', dot + 1))
      names.insert(s.key.substr(0, dot));
  }
  return {names.begin(), names.end()};
}

std::size_t SpecTable::push(Spec spec) {
  if (find(spec.key)) throw std::logic_error("parameter declared twice: " + spec.key);
  if (spec.kind == Kind::choice && spec.choices.empty()) throw std::logic_error("choice without choices: " + spec.key);
  specs_.push_back(std::move(spec));
  return specs_.size() - 1;
}

std::string SpecTable::markdown_reference(const std::string& title) const {
  std::ostringstream md;
  md << "# " << title << "\n\n"
     << "Generated from the parameter declarations (each library's `settings.cpp`, beside the\n"
     << "settings they set; the pipeline's own and the mounting in `pipeline/config.cpp`) by\n"
     << "`lungplan config-reference`; do not edit by hand. Paths in a config file are relative to\n"
     << "the file's folder; paths given as flags are relative to the current folder.\n";
  std::string section;
  for (const auto& s : specs_) {
    const std::string top = s.key.substr(0, s.key.find('.'));
    if (top != section) {
      section = top;
      md << "\n## `" << section << "`\n\n"
         << "| key | type | unit | default | range | flag | stages | meaning |\n"
         << "| --- | --- | --- | --- | --- | --- | --- | --- |\n";
    }
    std::string stages;
    for (const auto& st : s.stages) stages += (stages.empty() ? "" : ", ") + st;
    std::string range = range_text(s);
    std::replace(range.begin(), range.end(), '|', '/');
    md << "| `" << s.key << "` | " << kind_name(s.kind) << (s.nullable ? " (optional)" : "") << " | " << s.unit << " | "
       << default_text(s) << " | " << range << " | " << (s.flag.empty() ? "" : "`--" + s.flag + "`") << " | " << stages
       << " | " << s.help << " |\n";
  }
  return md.str();
}

void throw_unknown_key(const SpecTable& table, const std::string& key, const std::string& where) {
  const std::string near = did_you_mean(key, table.all_names());
  throw_usage(where + ": unknown key '" + key + "'" + (near.empty() ? "" : "; did you mean '" + near + "'?"));
}

std::string yaml_location(const std::string& file, const YAML::Mark& mark) {
  if (mark.line < 0) return "config '" + file + "'";
  return "config '" + file + "', line " + std::to_string(mark.line + 1);
}

YAML::Node load_yaml_file(const stdfs::path& path) {
  std::error_code ec;
  if (!stdfs::is_regular_file(path, ec))
    throw_usage("config '" + path.string() + "': " + (stdfs::exists(path, ec) ? "not a file" : "no such file"));
  try {
    YAML::Node doc = YAML::LoadFile(path.string());
    if (doc.IsNull()) return YAML::Node(YAML::NodeType::Map);
    return doc;
  } catch (const YAML::ParserException& e) {
    throw_usage("config '" + path.string() + "', line " + std::to_string(e.mark.line + 1) +
                ": YAML syntax error: " + e.msg);
  } catch (const YAML::BadFile&) {
    throw_usage("config '" + path.string() + "': cannot be read");
  }
}

bool key_names_member(std::string_view key, std::string_view member) {
  if (key.size() != member.size()) return false;
  for (std::size_t i = 0; i < key.size(); ++i) {
    const char k = key[i] == '.' ? '_' : key[i];
    const char m = member[i] == '.' ? '_' : member[i];
    if (k != m) return false;
  }
  return true;
}

}  // namespace lungplan::config
