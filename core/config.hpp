#pragma once
// Parameters declared once. Each parameter has a key, a type (deduced from the C++ member it
// binds), a unit, a range, a help text, an optional command-line flag and the stages whose
// results depend on it. From that one declaration come YAML validation (unknown keys with a
// did-you-mean, wrong types, out-of-range values: exit 2 naming the key and the file), the
// command-line flags and --help, the resolved settings recorded in each stage's manifest, and
// the generated reference in docs/config-reference.md. The default is the bound member's own
// initializer, so it is written down once as well.
#include <array>
#include <filesystem>
#include <functional>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "core/error.hpp"
#include "core/json.hpp"

namespace lungplan::config {

enum class Kind { automatic, boolean, integer, real, string, path, choice, vec3, vec3_list };

struct Spec {
  std::string key;              // dotted path in the YAML file, e.g. "planner.time_limit"
  std::string help;             // one sentence
  std::string unit;             // "mm", "s", "HU", "deg", "" for none
  Kind kind = Kind::automatic;  // deduced from the member's type; set for paths
  std::optional<double> min;    // inclusive bounds for numbers
  std::optional<double> max;
  std::vector<std::string> choices;  // allowed strings (makes the parameter a choice)
  std::string flag;                  // command-line flag without dashes; "" = none
  std::vector<std::string> stages;   // stages whose results depend on this parameter
  bool nullable = false;             // deduced: std::optional members may be absent
  json default_value;                // read from a default-constructed settings object
};

std::string kind_name(Kind kind);
// "real, mm, default 6, range [0.5, 20]"
std::string describe(const Spec& spec);
// YAML value -> JSON, validated against the spec. `where` prefixes every message.
json convert(const Spec& spec, const YAML::Node& value, const std::string& where,
             const std::filesystem::path& base_dir);
// Levenshtein-nearest candidate, or "" when nothing is close.
std::string did_you_mean(std::string_view wrong, const std::vector<std::string>& candidates);

namespace detail {
template <class T>
struct is_optional : std::false_type {};
template <class T>
struct is_optional<std::optional<T>> : std::true_type {
  using type = T;
};
template <class T>
constexpr Kind deduce_kind() {
  if constexpr (std::is_same_v<T, bool>)
    return Kind::boolean;
  else if constexpr (std::is_enum_v<T>)
    return Kind::choice;
  else if constexpr (std::is_integral_v<T>)
    return Kind::integer;
  else if constexpr (std::is_floating_point_v<T>)
    return Kind::real;
  else if constexpr (std::is_same_v<T, std::string>)
    return Kind::string;
  else if constexpr (std::is_same_v<T, std::array<double, 3>>)
    return Kind::vec3;
  else if constexpr (std::is_same_v<T, std::vector<std::array<double, 3>>>)
    return Kind::vec3_list;
  else
    static_assert(sizeof(T) == 0, "unsupported parameter type");
}
}  // namespace detail

// The table of declared parameters, independent of the settings type.
class SpecTable {
 public:
  const std::vector<Spec>& specs() const { return specs_; }
  const Spec* find(std::string_view key) const;
  bool is_section(std::string_view key) const;  // a proper prefix of some key
  std::vector<std::string> all_names() const;   // keys and sections, for did-you-mean
  std::string markdown_reference(const std::string& title) const;

 protected:
  std::size_t push(Spec spec);
  std::vector<Spec> specs_;
};

// Which keys a YAML file or a flag set, beyond the defaults (not to be confused with
// lungplan::Provenance, core/provenance.hpp: what made an artifact file).
struct GivenKeys {
  std::set<std::string> keys;  // keys and sections present in the file or on the command line
};

// A settings struct's declarations use its members' own names: LUNGPLAN_SETTING(airway_seed) names
// the member `airway_seed` and binds it, and add() refuses a key that is not the member's name
// with its dots read as underscores ("airway.seed"), so a key and the member it sets cannot drift.
// clang-format off
#define LUNGPLAN_SETTING(member) #member, [](auto& settings_) -> auto& { return settings_.member; }
// clang-format on

// "airway.seed" and "airway_seed" name the same member.
bool key_names_member(std::string_view key, std::string_view member);

template <class Root>
class Schema : public SpecTable {
 public:
  // A parameter bound to the member `member` (LUNGPLAN_SETTING), whose name the key must be.
  template <class Access>
  void add(Spec spec, std::string_view member, Access access) {
    if (!key_names_member(spec.key, member))
      throw_internal("parameter " + spec.key + " sets the member '" + std::string(member) +
                     "'; a key and its member have one name (dots for underscores)");
    add(std::move(spec), access);
  }

  // Another struct's schema (a library's settings) mounted under `prefix`: each of its keys
  // becomes "prefix.key", bound through access, a callable Root& -> Sub&. The defaults are
  // Root's, so a Root that sets up its member otherwise than Sub{} is told truthfully.
  template <class Sub, class Access>
  void mount(const std::string& prefix, const Schema<Sub>& sub, Access access) {
    for (std::size_t i = 0; i < sub.specs().size(); ++i) {
      Spec spec = sub.specs()[i];
      spec.key = prefix + "." + spec.key;
      auto get = sub.getter(i);
      auto set = sub.setter(i);
      Root defaults{};
      spec.default_value = get(access(defaults));
      push(std::move(spec));
      get_.push_back([access, get](const Root& r) { return get(access(const_cast<Root&>(r))); });
      set_.push_back([access, set](Root& r, const json& j) { set(access(r), j); });
    }
    for (const auto& rule : sub.rules())
      rules_.push_back(
          [access, rule](const Root& r, const std::string& where) { rule(access(const_cast<Root&>(r)), where); });
  }

  // A rule between keys (or on one key beyond its range): it throws a usage error naming `where`
  // (the config) and the keys. Registered beside the keys it reads (a library's settings.cpp) and
  // mounted with them, so that every reader of a config runs the same rules (validate()).
  using Rule = std::function<void(const Root&, const std::string& where)>;
  void rule(Rule r) { rules_.push_back(std::move(r)); }
  const std::vector<Rule>& rules() const { return rules_; }
  // Every rule, in the order they were registered and mounted.
  void validate(const Root& root, const std::string& where) const {
    for (const auto& r : rules_) r(root, where);
  }
  const std::function<json(const Root&)>& getter(std::size_t i) const { return get_.at(i); }
  const std::function<void(Root&, const json&)>& setter(std::size_t i) const { return set_.at(i); }

  // access: a callable Root& -> Member&. The member's initializer is the default.
  template <class Access>
  void add(Spec spec, Access access) {
    using Member = std::remove_reference_t<decltype(access(std::declval<Root&>()))>;
    using Value = typename std::conditional_t<detail::is_optional<Member>::value, detail::is_optional<Member>,
                                              std::type_identity<Member>>::type;
    if constexpr (std::is_enum_v<Value>) {
      // The choices of an enum are its JSON names (NLOHMANN_JSON_SERIALIZE_ENUM), declared once
      // with the enum; an enum value outside the table serializes as the table's first name.
      if (spec.choices.empty())
        for (int i = 0; i < 64; ++i) {
          const std::string name = json(Value(i)).template get<std::string>();
          if (i > 0 && name == spec.choices.front()) break;
          spec.choices.push_back(name);
        }
    }
    if (spec.kind == Kind::automatic) spec.kind = spec.choices.empty() ? detail::deduce_kind<Value>() : Kind::choice;
    spec.nullable = detail::is_optional<Member>::value;
    Root defaults{};
    spec.default_value = json(access(defaults));
    push(std::move(spec));
    get_.push_back([access](const Root& r) { return json(access(const_cast<Root&>(r))); });
    set_.push_back([access](Root& r, const json& j) { access(r) = j.get<Member>(); });
  }

  // Validates a whole YAML document and applies it to `root`. Paths resolve against base_dir.
  void apply_yaml(Root& root, const YAML::Node& doc, const std::string& file, const std::filesystem::path& base_dir,
                  GivenKeys& prov) const {
    walk(root, doc, "", file, base_dir, prov);
  }
  // One command-line override, `text` parsed as a YAML value; paths resolve against the CWD.
  void apply_override(Root& root, const std::string& key, const std::string& text, GivenKeys& prov) const {
    const Spec* spec = find(key);
    if (!spec) throw_unknown(key, "command line");
    YAML::Node node;
    try {
      node = YAML::Load(text);
    } catch (const YAML::Exception&) {
      node = YAML::Node(text);
    }
    set_value(root, *spec,
              convert(*spec, node, "command line, " + flag_or_key(*spec), std::filesystem::current_path()));
    prov.keys.insert(key);
  }
  json get(const Root& root, const std::string& key) const { return get_[index_of(key)](root); }
  // Resolved settings of every parameter a stage depends on, for its manifest.
  json settings_for_stage(const Root& root, const std::string& stage) const {
    json out = json::object();
    for (std::size_t i = 0; i < specs_.size(); ++i) {
      for (const auto& s : specs_[i].stages)
        if (s == stage) out[specs_[i].key] = get_[i](root);
    }
    return out;
  }

 private:
  static std::string flag_or_key(const Spec& s) { return s.flag.empty() ? s.key : "--" + s.flag; }
  std::size_t index_of(const std::string& key) const {
    for (std::size_t i = 0; i < specs_.size(); ++i)
      if (specs_[i].key == key) return i;
    throw std::logic_error("undeclared parameter " + key);
  }
  void set_value(Root& root, const Spec& spec, const json& value) const { set_[index_of(spec.key)](root, value); }
  [[noreturn]] void throw_unknown(const std::string& key, const std::string& where) const;
  void walk(Root& root, const YAML::Node& node, const std::string& prefix, const std::string& file,
            const std::filesystem::path& base_dir, GivenKeys& prov) const {
    if (!node.IsMap()) {
      const std::string what = prefix.empty() ? "the document" : "section '" + prefix + "'";
      throw_config(file, node.Mark(), what + " must be a mapping of keys to values");
    }
    std::set<std::string> seen;
    for (const auto& kv : node) {
      if (!kv.first.IsScalar())
        throw_config(file, kv.first.Mark(),
                     "a key must be a plain name, not a list or a mapping" +
                         (prefix.empty() ? std::string() : " (in section '" + prefix + "')"));
      const std::string name = kv.first.Scalar();
      if (!seen.insert(name).second)
        throw_config(file, kv.first.Mark(),
                     "key '" + (prefix.empty() ? name : prefix + "." + name) +
                         "' is given twice in the same mapping; give it once");
      const std::string key = prefix.empty() ? name : prefix + "." + name;
      const std::string where = location(file, kv.first.Mark()) + ", key '" + key + "'";
      if (const Spec* spec = find(key)) {
        set_value(root, *spec, convert(*spec, kv.second, where, base_dir));
        prov.keys.insert(key);
      } else if (is_section(key)) {
        prov.keys.insert(key);
        if (!kv.second.IsNull()) walk(root, kv.second, key, file, base_dir, prov);
      } else {
        throw_unknown(key, location(file, kv.first.Mark()));
      }
    }
  }
  static std::string location(const std::string& file, const YAML::Mark& mark);
  [[noreturn]] static void throw_config(const std::string& file, const YAML::Mark& mark, const std::string& msg);

  std::vector<std::function<json(const Root&)>> get_;
  std::vector<std::function<void(Root&, const json&)>> set_;
  std::vector<Rule> rules_;
};

[[noreturn]] void throw_unknown_key(const SpecTable& table, const std::string& key, const std::string& where);
std::string yaml_location(const std::string& file, const YAML::Mark& mark);
// Loads a YAML file; a missing file or a syntax error is a usage error naming the file and line.
YAML::Node load_yaml_file(const std::filesystem::path& path);

template <class Root>
void Schema<Root>::throw_unknown(const std::string& key, const std::string& where) const {
  throw_unknown_key(*this, key, where);
}
template <class Root>
std::string Schema<Root>::location(const std::string& file, const YAML::Mark& mark) {
  return yaml_location(file, mark);
}
template <class Root>
void Schema<Root>::throw_config(const std::string& file, const YAML::Mark& mark, const std::string& msg) {
  throw_usage(yaml_location(file, mark) + ": " + msg);
}

}  // namespace lungplan::config
