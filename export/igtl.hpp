#pragma once
// OpenIGTLink, what 3D Slicer's OpenIGTLinkIF and robot controllers speak: a workspace's found
// plans as messages of the library's own classes (no hand-packed bytes), sent to a server
// (lungplan-export --igtl) or served on request (lungplan igtl-serve).
//
// Per found plan, with the device names "<id>:<what>" (OpenIGTLink allows 20 characters: an id of
// more than 12 is shortened to its first 7, "~" and 4 hex digits of its hash; the full id is the
// elements' name):
//   POINT       <id>:target   the target (group "Target", radius 2.5 mm)
//   TRAJECTORY  <id>:traj     entry (the needle's start, the tube's tip) to target, type entry-target
//   POLYDATA    <id>:scope, <id>:tube, <id>:needle  each stage's tube of its diameter as the mesh
//               files have it (triangles), followed by its centreline (the plan's poses) as one line
//   TRANSFORM   <id>:pose<k>  the needle's poses, k = 0.. from its start: the plan file's matrices
// Coordinates are RAS millimetres, as Slicer's OpenIGTLinkIF reads them (the plan files are LPS:
// x and y change sign).
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.hpp"
#include "core/json.hpp"
#include "core/volume.hpp"

namespace lungplan::igtlink {

struct Endpoint {
  std::string host;
  int port = 0;
  std::string text() const { return host + ":" + std::to_string(port); }
};
// "HOST:PORT": a usage error naming the option `what` and the text otherwise.
Endpoint parse_endpoint(const std::string& text, const std::string& what);

// What one message is, for reports and tests.
struct MessageInfo {
  std::string type, device;
};

// The prefix of a plan's device names (see above).
std::string device_prefix(const std::string& plan_id);
// The plan file's LPS point in the messages' RAS.
Vec3 to_ras(const Vec3& lps);

// A workspace's found plans as packed messages, read once (an input error names a plan file that
// does not parse; a workspace without plan files is one too).
class Catalogue {
 public:
  explicit Catalogue(const Workspace& workspace);
  // Plan files' JSON as they are made (lungplan serve --igtl); those not found are left out.
  explicit Catalogue(const std::vector<json>& plans);
  ~Catalogue();
  Catalogue(const Catalogue&) = delete;
  Catalogue& operator=(const Catalogue&) = delete;
  std::size_t plans() const { return plans_; }
  std::vector<MessageInfo> messages() const;
  struct Entry;  // one packed message (export/igtl.cpp)
  const std::vector<Entry>& entries() const { return entries_; }

 private:
  void add(const json& plan_file, const std::string& where, std::vector<std::string>& prefixes);
  std::vector<Entry> entries_;
  std::size_t plans_ = 0;
};

// A POLYDATA message's body as the library's C API unpacks it. Its class, igtl::PolyDataMessage,
// never frees what its UnpackBody() allocates (OpenIGTLink 1.11: the points, lines and polygons of
// every message received are lost), so lungplan unpacks POLYDATA here and frees it.
struct PolyData {
  std::vector<Vec3> points;                                 // as sent (RAS mm)
  std::vector<std::vector<std::uint32_t>> lines, polygons;  // point indices of each cell
};
// nullopt when `body` (`size` bytes, a version 1 body: no extended header) is not POLYDATA's.
std::optional<PolyData> unpack_polydata(const void* body, std::uint64_t size);

// Connects to an OpenIGTLink server and sends every message of the catalogue, in order. An
// unreachable server or a failed send is an environment error (exit 1) naming the endpoint.
std::vector<MessageInfo> send(const Catalogue& catalogue, const Endpoint& to, double timeout_s = 10);

struct ServeOptions {
  std::string host = "127.0.0.1";          // loopback unless told: a robot's link is not the network's
  int port = 18944;                        // OpenIGTLink's registered port; 0: any free one (the ready line says which)
  std::size_t max_clients = 8;             // one more is closed at once (and logged)
  std::vector<std::string> allowed_peers;  // IPv4 addresses; non-empty: any other client is closed (and logged)
  double idle_timeout_s = 600;             // a client silent this long is dropped
  std::size_t max_body = 1 << 20;          // a message announcing a larger body is refused (client dropped)
};

// Answers, until a signal ends the process: GET_POINT, GET_TRAJ, GET_POLYDATA and GET_TRANS with
// the named device's message (no name: every message of that type), GET_STATUS with an OK status,
// GET_CAPABIL with the types it answers; an unknown device or query is answered with a STATUS
// (not found, unknown instruction). Other messages are read and ignored. A client that sends
// something that is not an OpenIGTLink header, or announces a body over `max_body`, is dropped
// and the others are served on. Prints "lungplan igtl-serve: serving N plans (M messages) on
// HOST:PORT" to `ready` when it listens.
[[noreturn]] void serve(const Catalogue& catalogue, const ServeOptions& options, std::ostream& ready);

}  // namespace lungplan::igtlink
