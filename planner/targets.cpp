#include "planner/targets.hpp"

#include <algorithm>
#include <cctype>
#include <map>
#include <sstream>

#include "core/error.hpp"
#include "core/fs.hpp"

namespace lungplan::planner {

std::string target_id_problem(const std::string& id) {
  if (id.empty()) return "it is empty";
  if (id.size() > 100) return "it is longer than 100 characters";
  if (id.front() == '.') return "it starts with a dot";
  for (const char c : id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.'))
      return std::string("it holds the character '") +
             (c >= 32 && c < 127 ? std::string(1, c) : "\\x" + std::to_string(int(static_cast<unsigned char>(c)))) +
             "'";
  if (id == "manifest" || id == "summary") return "the plan stage writes a file of that name itself";
  return "";
}

void check_target_ids(const std::vector<Target>& targets) {
  std::map<std::string, std::string> seen;
  for (const auto& t : targets) {
    const std::string where = t.where.empty() ? "target '" + t.id + "'" : t.where;
    if (const auto why = target_id_problem(t.id); !why.empty())
      throw_usage(where + ": target id '" + t.id + "' cannot name a plan file: " + why + "; an id may hold " +
                  kTargetIdRule);
    const auto [it, fresh] = seen.emplace(t.id, where);
    if (!fresh)
      throw_usage(where + ": target id '" + t.id + "' is given twice (first at " + it->second +
                  "); ids must be unique");
  }
}

std::vector<Target> read_targets_csv(const std::filesystem::path& path, Frame frame) {
  const std::string text = fs::read_text(path);
  std::istringstream in(text);
  std::string line;
  auto split = [](const std::string& s) {
    std::vector<std::string> out;
    std::string cell;
    std::istringstream ss(s);
    while (std::getline(ss, cell, ',')) {
      cell.erase(std::remove_if(cell.begin(), cell.end(), [](char c) { return c == ' ' || c == '\r' || c == '"'; }),
                 cell.end());
      out.push_back(cell);
    }
    return out;
  };
  if (!std::getline(in, line)) throw_input("targets file '" + path.string() + "' is empty");
  const auto header = split(line);
  auto column = [&](const std::string& name) {
    const auto it = std::find(header.begin(), header.end(), name);
    return it == header.end() ? -1 : int(it - header.begin());
  };
  const int cx = column("x"), cy = column("y"), cz = column("z"), cid = column("id");
  if (cx < 0 || cy < 0 || cz < 0)
    throw_input("targets file '" + path.string() + "' needs a header with columns x,y,z (and optionally id); got '" +
                line + "'");
  std::vector<Target> out;
  int row = 1;
  while (std::getline(in, line)) {
    ++row;
    if (line.find_first_not_of(" \r\t") == std::string::npos) continue;
    const auto cells = split(line);
    auto num = [&](int c) {
      if (c >= int(cells.size()))
        throw_input("targets file '" + path.string() + "', line " + std::to_string(row) + ": too few columns");
      try {
        std::size_t used = 0;
        const double v = std::stod(cells[std::size_t(c)], &used);
        if (used != cells[std::size_t(c)].size()) throw std::invalid_argument("");
        return v;
      } catch (const std::exception&) {
        throw_input("targets file '" + path.string() + "', line " + std::to_string(row) + ": '" +
                    cells[std::size_t(c)] + "' is not a number");
      }
    };
    Target t;
    t.lps = to_lps(Vec3(num(cx), num(cy), num(cz)), frame);
    t.id = cid >= 0 && cid < int(cells.size()) && !cells[std::size_t(cid)].empty()
               ? cells[std::size_t(cid)]
               : "target" + std::to_string(out.size() + 1);
    t.where = "targets file '" + path.string() + "', line " + std::to_string(row);
    out.push_back(t);
  }
  if (out.empty()) throw_input("targets file '" + path.string() + "' holds no targets");
  check_target_ids(out);
  return out;
}

}  // namespace lungplan::planner
