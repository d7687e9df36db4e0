#include "core/grid.hpp"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <sstream>

#include "core/error.hpp"

namespace lungplan {

Index3 Grid::nearest_index(const Vec3& world) const {
  const Vec3 c = to_index(world);
  return {std::int64_t(std::llround(c.x())), std::int64_t(std::llround(c.y())), std::int64_t(std::llround(c.z()))};
}

bool Grid::same_as(const Grid& o, double tol_mm, double tol_dir) const {
  return size == o.size && (spacing - o.spacing).cwiseAbs().maxCoeff() <= tol_mm &&
         (origin - o.origin).cwiseAbs().maxCoeff() <= tol_mm &&
         (direction - o.direction).cwiseAbs().maxCoeff() <= tol_dir;
}

std::string Grid::describe() const {
  std::ostringstream os;
  os.precision(4);
  os << size[0] << " x " << size[1] << " x " << size[2] << " voxels of " << spacing.x() << " x " << spacing.y() << " x "
     << spacing.z() << " mm, origin (" << origin.x() << ", " << origin.y() << ", " << origin.z() << ")";
  return os.str();
}

std::string message_number(double v) {
  std::ostringstream os;
  os.precision(4);
  os << v;
  return os.str();
}

std::string point_text(const Vec3& p) {
  return "(" + message_number(p.x()) + ", " + message_number(p.y()) + ", " + message_number(p.z()) + ")";
}

void throw_write_failed(const std::string& path, int err) {
  if (err == ENOSPC || err == EDQUOT) throw NoSpace("cannot write '" + path + "': no space left on the disk");
  throw Error(ExitCode::input,
              "cannot write '" + path + "' (" +
                  (err != 0 ? std::string(std::strerror(err)) : std::string("disk full or read-only?")) + ")");
}

std::string Error::full_message() const {
  std::string out = what();
  for (const auto& c : context_) out += "\n  while " + c;
  return out;
}

}  // namespace lungplan
