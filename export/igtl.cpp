// OpenIGTLink messages of a workspace's plans, sent or served (export/igtl.hpp). The library's
// headers stay in this file.
#include "export/igtl.hpp"

#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <charconv>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <list>
#include <memory>
#include <ostream>
#include <thread>

#include <arpa/inet.h>
#include <igtlCapabilityMessage.h>
#include <igtlClientSocket.h>
#include <igtlMessageHeader.h>
#include <igtlPointMessage.h>
#include <igtlPolyDataMessage.h>
#include <igtlServerSocket.h>
#include <igtlStatusMessage.h>
#include <igtlTrajectoryMessage.h>
#include <igtlTransformMessage.h>
#include <igtl_header.h>
#include <igtl_polydata.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>

#include "core/error.hpp"
#include "core/json.hpp"
#include "core/robot.hpp"
#include "export/scene.hpp"
#include "planner/plan.hpp"

namespace lungplan::igtlink {

struct Catalogue::Entry {
  std::string type, device;
  igtl::MessageBase::Pointer message;  // packed
};

namespace {

constexpr std::size_t kDeviceNameMax = 20;  // IGTL_HEADER_NAME_SIZE
constexpr std::size_t kElementNameMax = 63;

std::uint8_t byte(float v) { return std::uint8_t(std::lround(255.0f * std::clamp(v, 0.0f, 1.0f))); }

void position(igtlFloat32 out[3], const Vec3& lps) {
  const Vec3 r = to_ras(lps);
  for (int i = 0; i < 3; ++i) out[i] = igtlFloat32(r[i]);
}

template <class M>
Catalogue::Entry packed(igtl::SmartPointer<M> m, const std::string& device) {
  if (device.size() > kDeviceNameMax) throw_internal("OpenIGTLink device name '" + device + "' is over 20 characters");
  m->SetDeviceName(device.c_str());
  m->SetTimeStamp(0, 0);
  m->Pack();
  return {m->GetDeviceType(), device, igtl::MessageBase::Pointer(m.GetPointer())};
}

Catalogue::Entry target_point(const planner::Plan& plan, const std::string& prefix) {
  auto e = igtl::PointElement::New();
  e->SetName(plan.id.substr(0, kElementNameMax).c_str());
  e->SetGroupName("Target");
  const auto c = exporter::palette::target;
  e->SetRGBA(byte(c[0]), byte(c[1]), byte(c[2]), 255);
  igtlFloat32 p[3];
  position(p, plan.target);
  e->SetPosition(p);
  e->SetRadius(2.5f);
  auto m = igtl::PointMessage::New();
  m->AddPointElement(e);
  return packed(m, prefix + ":target");
}

Catalogue::Entry trajectory(const planner::Plan& plan, const std::string& prefix, double needle_radius) {
  auto e = igtl::TrajectoryElement::New();
  e->SetName(plan.id.substr(0, kElementNameMax).c_str());
  e->SetGroupName("Needle");
  e->SetType(igtl::TrajectoryElement::TYPE_ENTRY_TARGET);
  const auto c = exporter::palette::needle;
  e->SetRGBA(byte(c[0]), byte(c[1]), byte(c[2]), 255);
  igtlFloat32 entry[3], target[3];
  position(entry, plan.needle.front().p);
  position(target, plan.target);
  e->SetEntryPosition(entry);
  e->SetTargetPosition(target);
  e->SetRadius(igtlFloat32(needle_radius));
  auto m = igtl::TrajectoryMessage::New();
  m->AddTrajectoryElement(e);
  return packed(m, prefix + ":traj");
}

// The stage's tube as the mesh files have it, then its centreline as one line.
Catalogue::Entry stage_polydata(const planner::PlanStage& stage, const std::string& device, double radius,
                                std::array<float, 3> colour) {
  const exporter::Mesh mesh = exporter::tube(std::string(stage.name), *stage.poses, radius, colour);
  auto points = igtl::PolyDataPointArray::New();
  for (const auto& v : mesh.vertices) {
    const Vec3 r = to_ras(v);
    points->AddPoint(igtlFloat32(r.x()), igtlFloat32(r.y()), igtlFloat32(r.z()));
  }
  auto polygons = igtl::PolyDataCellArray::New();
  for (const auto& t : mesh.triangles) {
    igtlUint32 cell[3] = {igtlUint32(t[0]), igtlUint32(t[1]), igtlUint32(t[2])};
    polygons->AddCell(3, cell);
  }
  std::list<igtlUint32> line;
  for (const auto& q : *stage.poses) {
    const Vec3 r = to_ras(q.p);
    line.push_back(igtlUint32(points->GetNumberOfPoints()));
    points->AddPoint(igtlFloat32(r.x()), igtlFloat32(r.y()), igtlFloat32(r.z()));
  }
  auto lines = igtl::PolyDataCellArray::New();
  lines->AddCell(line);
  auto m = igtl::PolyDataMessage::New();
  m->SetPoints(points);
  m->SetPolygons(polygons);
  m->SetLines(lines);
  return packed(m, device);
}

Catalogue::Entry pose_transform(const Mat3& frame, const Vec3& p, const std::string& device) {
  // RAS = D * LPS with D = diag(-1, -1, 1): the rotation's rows 0 and 1 change sign (det D = 1).
  const Vec3 r = to_ras(p);
  igtl::Matrix4x4 m;
  for (int row = 0; row < 3; ++row) {
    const double s = row < 2 ? -1.0 : 1.0;
    for (int c = 0; c < 3; ++c) m[row][c] = float(s * frame(row, c));
    m[row][3] = float(r[row]);
  }
  m[3][0] = m[3][1] = m[3][2] = 0;
  m[3][3] = 1;
  auto msg = igtl::TransformMessage::New();
  msg->SetMatrix(m);
  return packed(msg, device);
}

struct StageLook {
  const char* device;
  double diameter_mm;
  std::array<float, 3> colour;
};

StageLook stage_look(std::string_view name, const RobotSettings& robot) {
  if (name == "bronchoscope") return {"scope", robot.bronchoscope_diameter_mm, exporter::palette::bronchoscope};
  if (name == "tube") return {"tube", robot.tube_diameter_mm, exporter::palette::tube};
  return {"needle", robot.needle_diameter_mm, exporter::palette::needle};
}

// The robot a plan file states (its diameters draw the tubes); the defaults where it is silent.
RobotSettings plan_robot(const json& file) {
  RobotSettings r;
  const json robot = file.value("robot", json::object());
  r.bronchoscope_diameter_mm = robot.value("bronchoscope_diameter_mm", r.bronchoscope_diameter_mm);
  r.tube_diameter_mm = robot.value("tube_diameter_mm", r.tube_diameter_mm);
  r.needle_diameter_mm = robot.value("needle_diameter_mm", r.needle_diameter_mm);
  return r;
}

}  // namespace

Vec3 to_ras(const Vec3& lps) { return {-lps.x(), -lps.y(), lps.z()}; }

std::string device_prefix(const std::string& id) {
  if (id.size() <= 12) return id;
  std::uint32_t h = 2166136261u;  // FNV-1a
  for (unsigned char c : id) h = (h ^ c) * 16777619u;
  char hex[8];
  std::snprintf(hex, sizeof hex, "%04x", unsigned(h & 0xffffu));
  return id.substr(0, 7) + "~" + hex;
}

Endpoint parse_endpoint(const std::string& text, const std::string& what) {
  const auto colon = text.rfind(':');
  Endpoint e;
  int port = -1;
  if (colon != std::string::npos && colon > 0) {
    e.host = text.substr(0, colon);
    const char* first = text.data() + colon + 1;
    const char* last = text.data() + text.size();
    const auto [end, ec] = std::from_chars(first, last, port);
    if (ec != std::errc() || end != last || first == last) port = -1;
  }
  if (port < 1 || port > 65535)
    throw_usage(what + " '" + text + "' is not HOST:PORT (a host name or address and a port 1-65535)");
  e.port = port;
  return e;
}

Catalogue::Catalogue(const Workspace& workspace) {
  const auto files = workspace.plan_files();
  if (files.empty())
    throw_input("no plan files in '" + workspace.folder(artifacts::plans_dir).string() +
                "': run lungplan-plan first (OpenIGTLink sends the plans)");
  std::vector<std::string> prefixes;
  for (const auto& file : files) add(read_json_file(file), file.string(), prefixes);
}

Catalogue::Catalogue(const std::vector<json>& plans) {
  std::vector<std::string> prefixes;
  for (const auto& j : plans) add(j, "plan " + j.value("id", std::string("?")), prefixes);
}

void Catalogue::add(const json& j, const std::string& where, std::vector<std::string>& prefixes) {
  const planner::Plan plan = planner::Plan::from_json(j, where);
  if (!plan.found()) return;
  const std::string prefix = device_prefix(plan.id);
  if (std::find(prefixes.begin(), prefixes.end(), prefix) != prefixes.end())
    throw_input("plans '" + where + "' and another share the OpenIGTLink device prefix '" + prefix +
                "': give the plans ids that differ in their first 12 characters");
  prefixes.push_back(prefix);
  const RobotSettings robot = plan_robot(j);
  ++plans_;
  entries_.push_back(target_point(plan, prefix));
  entries_.push_back(trajectory(plan, prefix, 0.5 * robot.needle_diameter_mm));
  for (const auto& stage : plan.stages()) {
    const StageLook look = stage_look(stage.name, robot);
    entries_.push_back(stage_polydata(stage, prefix + ":" + look.device, 0.5 * look.diameter_mm, look.colour));
  }
  std::vector<Vec3> dirs;
  for (const auto& q : plan.needle) dirs.push_back(q.t);
  const auto frames = planner::frames_along(dirs);
  for (std::size_t k = 0; k < plan.needle.size(); ++k)
    entries_.push_back(pose_transform(frames[k], plan.needle[k].p, prefix + ":pose" + std::to_string(k)));
}

Catalogue::~Catalogue() = default;

std::vector<MessageInfo> Catalogue::messages() const {
  std::vector<MessageInfo> out;
  for (const auto& e : entries_) out.push_back({e.type, e.device});
  return out;
}

std::vector<MessageInfo> send(const Catalogue& catalogue, const Endpoint& to, double timeout_s) {
  auto socket = igtl::ClientSocket::New();
  if (socket->ConnectToServer(to.host.c_str(), to.port) != 0)
    throw_internal("could not connect to the OpenIGTLink server at " + to.text() +
                   " (is it listening? Slicer: OpenIGTLinkIF, a server connector on that port)");
  socket->SetSendTimeout(int(timeout_s * 1000));
  std::vector<MessageInfo> sent;
  for (const auto& e : catalogue.entries()) {
    if (socket->Send(e.message->GetPackPointer(), e.message->GetPackSize()) == 0) {
      socket->CloseSocket();
      throw_internal("the OpenIGTLink server at " + to.text() + " stopped taking messages after " +
                     std::to_string(sent.size()) + " of " + std::to_string(catalogue.entries().size()) + " (at " +
                     e.type + " " + e.device + ")");
    }
    sent.push_back({e.type, e.device});
  }
  socket->CloseSocket();
  return sent;
}

namespace {

// The cells of a (N, i1, ..., iN)* array of `bytes` bytes; false when one runs past the end.
bool cells(const igtl_uint32* data, igtl_uint32 bytes, std::vector<std::vector<std::uint32_t>>& out) {
  const std::size_t n = bytes / sizeof(igtl_uint32);
  for (std::size_t at = 0; at < n;) {
    const std::size_t count = data[at];
    if (at + 1 + count > n) return false;
    out.emplace_back(data + at + 1, data + at + 1 + count);
    at += 1 + count;
  }
  return true;
}

}  // namespace

std::optional<PolyData> unpack_polydata(const void* body, std::uint64_t size) {
  // igtl_polydata_unpack reads the body in place (converting its byte order): a copy of it.
  std::vector<unsigned char> bytes(static_cast<const unsigned char*>(body),
                                   static_cast<const unsigned char*>(body) + size);
  igtl_polydata_info info;
  igtl_polydata_init_info(&info);
  struct Freed {
    igtl_polydata_info& i;
    ~Freed() { igtl_polydata_free_info(&i); }
  } freed{info};
  if (size < sizeof(igtl_polydata_header) ||
      igtl_polydata_unpack(IGTL_TYPE_PREFIX_NONE, bytes.data(), &info, size) == 0)
    return std::nullopt;
  PolyData out;
  for (igtl_uint32 i = 0; i < info.header.npoints; ++i)
    out.points.emplace_back(info.points[3 * i], info.points[3 * i + 1], info.points[3 * i + 2]);
  if ((info.lines && !cells(info.lines, info.header.size_lines, out.lines)) ||
      (info.polygons && !cells(info.polygons, info.header.size_polygons, out.polygons)))
    return std::nullopt;
  return out;
}

namespace {

// The library's server socket bound to one address (its own CreateServer binds every interface).
class BoundServer : public igtl::ServerSocket {
 public:
  using Self = BoundServer;
  using Superclass = igtl::ServerSocket;
  using Pointer = igtl::SmartPointer<Self>;
  igtlTypeMacro(BoundServer, igtl::ServerSocket);
  igtlNewMacro(BoundServer);

  // The next client within `timeout_ms` (nullptr when none came), accepted here rather than by
  // the library so that its address is known: a peer not in `allowed` (when it is not empty) is
  // closed at once and nullptr returned, `refused` set to its address.
  igtl::ClientSocket::Pointer next_client(int timeout_ms, const std::vector<std::string>& allowed,
                                          std::string& refused);

  void listen_on(const std::string& host, int port) {
    addrinfo hints{};
    hints.ai_family = AF_INET;
    hints.ai_socktype = SOCK_STREAM;
    addrinfo* found = nullptr;
    if (getaddrinfo(host.c_str(), nullptr, &hints, &found) != 0 || !found)
      throw_usage("--host '" + host + "' is not an IPv4 address or a known host name");
    sockaddr_in addr = *reinterpret_cast<sockaddr_in*>(found->ai_addr);
    freeaddrinfo(found);
    addr.sin_port = htons(std::uint16_t(port));
    m_SocketDescriptor = CreateSocket();
    const int yes = 1;
    setsockopt(m_SocketDescriptor, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    if (m_SocketDescriptor < 0 || bind(m_SocketDescriptor, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
        Listen(m_SocketDescriptor) != 0)
      throw_internal("could not listen on " + host + ":" + std::to_string(port) + " (is the port in use?)");
  }
};

// A client socket over a descriptor accepted by BoundServer (the library's own ServerSocket is
// the only other class that may set one).
class AcceptedSocket : public igtl::ClientSocket {
 public:
  using Self = AcceptedSocket;
  using Superclass = igtl::ClientSocket;
  using Pointer = igtl::SmartPointer<Self>;
  igtlTypeMacro(AcceptedSocket, igtl::ClientSocket);
  igtlNewMacro(AcceptedSocket);
  void adopt(int fd) { m_SocketDescriptor = fd; }
};

igtl::ClientSocket::Pointer BoundServer::next_client(int timeout_ms, const std::vector<std::string>& allowed,
                                                     std::string& refused) {
  refused.clear();
  pollfd p{m_SocketDescriptor, POLLIN, 0};
  if (::poll(&p, 1, timeout_ms) <= 0 || !(p.revents & POLLIN)) return nullptr;
  sockaddr_in peer{};
  socklen_t len = sizeof peer;
  const int fd = ::accept4(m_SocketDescriptor, reinterpret_cast<sockaddr*>(&peer), &len, SOCK_CLOEXEC);
  if (fd < 0) return nullptr;
  char text[INET_ADDRSTRLEN] = {};
  ::inet_ntop(AF_INET, &peer.sin_addr, text, sizeof text);
  if (!allowed.empty() && std::find(allowed.begin(), allowed.end(), std::string(text)) == allowed.end()) {
    ::close(fd);
    refused = text;
    return nullptr;
  }
  auto client = AcceptedSocket::New();
  client->adopt(fd);
  return client.GetPointer();
}

bool printable_type(const char* type) {
  const std::string t(type);
  return !t.empty() && std::all_of(t.begin(), t.end(), [](unsigned char c) { return std::isprint(c) != 0; });
}

// Reads exactly n bytes, waiting at most the socket's receive timeout between pieces.
bool read_fully(igtl::Socket& s, void* data, int n) { return n == 0 || s.Receive(data, n) == n; }

class Session {
 public:
  Session(const Catalogue& c, const ServeOptions& o, const igtl::ClientSocket::Pointer& s)
      : catalogue_(c), options_(o), socket_(s) {}

  void run() {
    while (next()) {
    }
    socket_->CloseSocket();
  }

 private:
  // One request; false when the client is gone or dropped.
  bool next() {
    auto header = igtl::MessageHeader::New();
    header->InitPack();
    auto* bytes = static_cast<char*>(header->GetPackPointer());
    // The first byte: wait in short steps, so that an idle client is noticed.
    socket_->SetReceiveTimeout(500);
    double idle = 0;
    for (;;) {
      const int n = socket_->Receive(bytes, 1);
      if (n == 1) break;
      if (n == 0) return false;  // closed
      idle += 0.5;
      if (idle >= options_.idle_timeout_s) return false;
    }
    socket_->SetReceiveTimeout(5000);
    if (!read_fully(*socket_, bytes + 1, header->GetPackSize() - 1)) return false;
    // The header's version and body size as the library's C API reads them (the class keeps the
    // size as an int, which a hostile 64-bit size would overflow).
    igtl_header raw;
    std::memcpy(&raw, bytes, sizeof raw);
    igtl_header_convert_byte_order(&raw);
    header->Unpack();
    if ((raw.version != 1 && raw.version != 2) || !printable_type(header->GetDeviceType()) ||
        raw.body_size > options_.max_body)
      return false;  // not OpenIGTLink, or more than a query needs: dropped
    std::vector<char> discard(std::size_t(raw.body_size));
    if (!read_fully(*socket_, discard.data(), int(raw.body_size))) return false;
    return answer(header->GetDeviceType(), header->GetDeviceName());
  }

  bool answer(const std::string& type, const std::string& device) {
    static const std::pair<const char*, const char*> queries[] = {
        {"GET_POINT", "POINT"}, {"GET_TRAJ", "TRAJ"}, {"GET_POLYDATA", "POLYDATA"}, {"GET_TRANS", "TRANSFORM"}};
    for (const auto& [query, reply] : queries) {
      if (type != query) continue;
      bool any = false;
      for (const auto& e : catalogue_.entries())
        if (e.type == reply && (device.empty() || e.device == device)) {
          any = true;
          if (!socket_->Send(e.message->GetPackPointer(), e.message->GetPackSize())) return false;
        }
      return any || status(igtl::StatusMessage::STATUS_NOT_FOUND, device,
                           "no " + std::string(reply) + " '" + device + "' in this workspace");
    }
    if (type == "GET_STATUS")
      return status(
          igtl::StatusMessage::STATUS_OK, device,
          std::to_string(catalogue_.plans()) + " plans, " + std::to_string(catalogue_.entries().size()) + " messages");
    if (type == "GET_CAPABIL") {
      auto m = igtl::CapabilityMessage::New();
      m->SetTypes({"GET_POINT", "GET_TRAJ", "GET_POLYDATA", "GET_TRANS", "GET_STATUS", "GET_CAPABIL"});
      m->SetDeviceName(device.c_str());
      m->Pack();
      return socket_->Send(m->GetPackPointer(), m->GetPackSize()) != 0;
    }
    if (type.rfind("GET_", 0) == 0)
      return status(igtl::StatusMessage::STATUS_UNKNOWN_INSTRUCTION, device, "lungplan does not answer " + type);
    return true;  // a message pushed to us: read and ignored
  }

  bool status(int code, const std::string& device, const std::string& text) {
    auto m = igtl::StatusMessage::New();
    m->SetDeviceName(device.c_str());
    m->SetCode(code);
    m->SetStatusString(text.c_str());
    m->Pack();
    return socket_->Send(m->GetPackPointer(), m->GetPackSize()) != 0;
  }

  const Catalogue& catalogue_;
  const ServeOptions& options_;
  igtl::ClientSocket::Pointer socket_;
};

}  // namespace

void serve(const Catalogue& catalogue, const ServeOptions& options, std::ostream& ready) {
  auto server = BoundServer::New();
  server->listen_on(options.host, options.port);
  ready << "lungplan igtl-serve: serving " << catalogue.plans() << " plans (" << catalogue.entries().size()
        << " messages) on " << options.host << ":" << server->GetServerPort() << std::endl;
  std::atomic<std::size_t> clients{0};
  std::string refused;
  for (;;) {
    igtl::ClientSocket::Pointer client = server->next_client(1000, options.allowed_peers, refused);
    if (!refused.empty())
      std::cerr << "lungplan igtl-serve: refused a client from " << refused << " (not an --allow-peer)" << std::endl;
    if (!client) continue;
    if (clients.load() >= options.max_clients) {
      std::cerr << "lungplan igtl-serve: refused a client: " << options.max_clients << " are connected (--max-clients)"
                << std::endl;
      client->CloseSocket();
      continue;
    }
    ++clients;
    // The catalogue and options outlive every session: serve() never returns.
    std::thread([&catalogue, &options, &clients, client] {
      Session(catalogue, options, client).run();
      --clients;
    }).detach();
  }
}

}  // namespace lungplan::igtlink
