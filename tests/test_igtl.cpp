// OpenIGTLink: the plans sent to a real server (a receiver on the library's own server socket and
// message classes) and served by `lungplan igtl-serve`, checked message by message against the
// plan files; hostile clients dropped while the others are answered.
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <thread>

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <igtlClientSocket.h>
#include <igtlMessageHeader.h>
#include <igtlPointMessage.h>
#include <igtlPolyDataMessage.h>
#include <igtlServerSocket.h>
#include <igtlStatusMessage.h>
#include <igtlTrajectoryMessage.h>
#include <igtlTransformMessage.h>
#include <igtl_header.h>

#include "core/json.hpp"
#include "export/igtl.hpp"
#include "planner/plan.hpp"
#include "tests/helpers.hpp"

using namespace lungplan;
namespace stdfs = std::filesystem;

namespace {

// One message as the receiver unpacked it (CRC checked).
struct Received {
  std::string type, device;
  std::vector<Vec3> points;                  // POINT elements, POLYDATA points
  std::vector<std::vector<unsigned>> lines;  // POLYDATA lines
  std::size_t polygons = 0;
  Vec3 entry = Vec3::Zero(), target = Vec3::Zero();  // TRAJECTORY
  std::string element_name;
  std::array<std::array<double, 4>, 4> matrix{};  // TRANSFORM
  int status = -1;                                // STATUS
};

Vec3 vec(const igtlFloat32 p[3]) { return {p[0], p[1], p[2]}; }
// RAS from the plan files' LPS, as Slicer has it (written here, not taken from the code tested).
Vec3 ras(const Vec3& lps) { return {-lps.x(), -lps.y(), lps.z()}; }

template <class M>
igtl::SmartPointer<M> body_of(igtl::Socket& s, const igtl::MessageHeader::Pointer& header) {
  auto m = M::New();
  m->SetMessageHeader(header);
  m->AllocatePack();
  if (m->GetPackBodySize() > 0 && s.Receive(m->GetPackBodyPointer(), m->GetPackBodySize()) != m->GetPackBodySize())
    return nullptr;
  if (!(m->Unpack(1) & igtl::MessageHeader::UNPACK_BODY)) return nullptr;  // CRC or body broken
  return m;
}

// The next message on the socket; nullopt when the peer closed (or timed out).
std::optional<Received> receive(igtl::Socket& s) {
  auto header = igtl::MessageHeader::New();
  header->InitPack();
  if (s.Receive(header->GetPackPointer(), header->GetPackSize()) != header->GetPackSize()) return std::nullopt;
  header->Unpack();
  Received r;
  r.type = header->GetDeviceType();
  r.device = header->GetDeviceName();
  if (r.type == "POINT") {
    auto m = body_of<igtl::PointMessage>(s, header);
    if (!m) return std::nullopt;
    for (int i = 0; i < m->GetNumberOfPointElement(); ++i) {
      igtl::PointElement::Pointer e;
      m->GetPointElement(i, e);
      igtlFloat32 p[3];
      e->GetPosition(p);
      r.points.push_back(vec(p));
      r.element_name = e->GetName();
    }
  } else if (r.type == "TRAJ") {
    auto m = body_of<igtl::TrajectoryMessage>(s, header);
    if (!m || m->GetNumberOfTrajectoryElement() != 1) return std::nullopt;
    igtl::TrajectoryElement::Pointer e;
    m->GetTrajectoryElement(0, e);
    igtlFloat32 a[3], b[3];
    e->GetEntryPosition(a);
    e->GetTargetPosition(b);
    r.entry = vec(a), r.target = vec(b);
    r.element_name = e->GetName();
  } else if (r.type == "POLYDATA") {
    // The body CRC-checked by the library's base class, unpacked by lungplan's (the library's
    // PolyDataMessage leaks what it unpacks: igtlink::unpack_polydata).
    auto m = body_of<igtl::MessageBase>(s, header);
    if (!m) return std::nullopt;
    const auto poly = igtlink::unpack_polydata(m->GetPackBodyPointer(), std::uint64_t(m->GetPackBodySize()));
    if (!poly) return std::nullopt;
    r.points = poly->points;
    r.polygons = poly->polygons.size();
    for (const auto& line : poly->lines) r.lines.push_back({line.begin(), line.end()});
  } else if (r.type == "TRANSFORM") {
    auto m = body_of<igtl::TransformMessage>(s, header);
    if (!m) return std::nullopt;
    igtl::Matrix4x4 t;
    m->GetMatrix(t);
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) r.matrix[std::size_t(i)][std::size_t(j)] = t[i][j];
  } else if (r.type == "STATUS") {
    auto m = body_of<igtl::StatusMessage>(s, header);
    if (!m) return std::nullopt;
    r.status = m->GetCode();
  } else {
    return std::nullopt;
  }
  return r;
}

}  // namespace

// The small phantom planned through `plan`, its plans read back: one workspace for the suite.
// Outside the anonymous namespace: gtest's test classes derive from it (GCC's subobject-linkage
// warning in the unity build otherwise).
class Igtl : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    // Outside a test TempDir takes its name as given: each test's process (ctest runs them side by
    // side) gets its own.
    dir_ = new test::TempDir("igtl-" + std::to_string(::getpid()));
    test::copy_small_workspace(*dir_);
    config_ = (*dir_ / "igtl.yaml").string();
    test::write_text(config_,
                     "workspace: ws\nthreads: 1\ninput:\n  phantom: {seed: 3, preset: small}\nplanner:\n"
                     "  time_limit: 2\n  first_only: true\n  seed: 3\nexport:\n  images: false\n  pages: false\n"
                     "  stl: false\n  ply: false\n");
    const auto r = test::run_tool("lungplan", "run " + config_ + " --until plan -q");
    ASSERT_EQ(r.exit_code, 0) << r.err;
    for (const auto& f : Workspace(*dir_ / "ws").plan_files()) {
      auto p = planner::Plan::read(f);
      if (p.found()) plans_.push_back(std::move(p)), files_.push_back(read_json_file(f));
    }
    ASSERT_FALSE(plans_.empty()) << "the small phantom gave no plan to send";
  }
  static void TearDownTestSuite() { delete dir_; }
  static stdfs::path workspace() { return *dir_ / "ws"; }

  static inline test::TempDir* dir_ = nullptr;
  static inline std::string config_;
  static inline std::vector<planner::Plan> plans_;
  static inline std::vector<json> files_;

  // The messages of every plan, as a catalogue of this workspace makes them.
  static std::size_t expected_messages() {
    std::size_t n = 0;
    for (const auto& p : plans_) n += 2 + p.stages().size() + p.needle.size();
    return n;
  }
};

namespace {

void expect_near(const Vec3& a, const Vec3& b, const std::string& what) {
  EXPECT_LE((a - b).norm(), 0.01) << what << ": " << a.transpose() << " against " << b.transpose();
}

// Every message of a plan equals the plan file to 0.01 mm, in RAS.
void check_plan(const planner::Plan& plan, const std::map<std::string, Received>& by_device) {
  const std::string p = igtlink::device_prefix(plan.id);
  ASSERT_TRUE(by_device.count(p + ":target")) << plan.id;
  const Received& point = by_device.at(p + ":target");
  EXPECT_EQ(point.type, "POINT");
  EXPECT_EQ(point.element_name, plan.id);
  ASSERT_EQ(point.points.size(), 1u);
  expect_near(point.points[0], ras(plan.target), plan.id + " target");

  ASSERT_TRUE(by_device.count(p + ":traj")) << plan.id;
  const Received& traj = by_device.at(p + ":traj");
  EXPECT_EQ(traj.type, "TRAJ");
  expect_near(traj.entry, ras(plan.needle.front().p), plan.id + " trajectory entry");
  expect_near(traj.target, ras(plan.target), plan.id + " trajectory target");

  const std::map<std::string_view, std::string> device{
      {"bronchoscope", "scope"}, {"tube", "tube"}, {"needle", "needle"}};
  for (const auto& stage : plan.stages()) {
    const std::string name = p + ":" + device.at(stage.name);
    ASSERT_TRUE(by_device.count(name)) << name;
    const Received& poly = by_device.at(name);
    EXPECT_EQ(poly.type, "POLYDATA");
    const std::size_t n = stage.poses->size();
    EXPECT_EQ(poly.polygons, 32 * (n - 1) + 32) << name << ": 16 sides, two caps";
    ASSERT_EQ(poly.lines.size(), 1u) << name;
    ASSERT_EQ(poly.lines[0].size(), n) << name;
    for (std::size_t k = 0; k < n; ++k) {
      ASSERT_LT(poly.lines[0][k], poly.points.size());
      expect_near(poly.points[poly.lines[0][k]], ras((*stage.poses)[k].p),
                  name + " centreline point " + std::to_string(k));
    }
  }
}

// The needle's poses: the plan file's matrices (row by row, LPS) with rows x and y negated.
void check_poses(const json& file, const std::string& id, const std::map<std::string, Received>& by_device) {
  const std::string p = igtlink::device_prefix(id);
  const auto& poses = file.at("stages").at("needle");
  ASSERT_FALSE(poses.empty());
  for (std::size_t k = 0; k < poses.size(); ++k) {
    const std::string name = p + ":pose" + std::to_string(k);
    ASSERT_TRUE(by_device.count(name)) << name;
    const Received& t = by_device.at(name);
    EXPECT_EQ(t.type, "TRANSFORM");
    for (std::size_t r = 0; r < 3; ++r)
      for (std::size_t c = 0; c < 4; ++c) {
        const double want = (r < 2 ? -1.0 : 1.0) * poses[k][r * 4 + c].get<double>();
        EXPECT_NEAR(t.matrix[r][c], want, c == 3 ? 0.01 : 1e-5) << name << " (" << r << ", " << c << ")";
      }
  }
  EXPECT_FALSE(by_device.count(p + ":pose" + std::to_string(poses.size()))) << "more poses than the plan has";
}

}  // namespace

namespace {

// A receiver on the library's server socket: takes one connection and keeps what it is sent
// until the sender closes.
class Receiver {
 public:
  Receiver() : server_(igtl::ServerSocket::New()) {
    if (server_->CreateServer(0) != 0) throw std::runtime_error("no server socket");
    port_ = server_->GetServerPort();
    thread_ = std::thread([this] {
      igtl::ClientSocket::Pointer client;
      for (int i = 0; i < 600 && !client && !stop_; ++i) client = server_->WaitForConnection(200);
      if (!client) return;
      client->SetReceiveTimeout(20000);
      while (auto m = receive(*client)) got_.push_back(std::move(*m));
      client->CloseSocket();
    });
  }
  ~Receiver() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  int port() const { return port_; }
  const std::vector<Received>& wait() {
    thread_.join();
    return got_;
  }

 private:
  igtl::ServerSocket::Pointer server_;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  std::vector<Received> got_;
};

std::map<std::string, Received> by_device(const std::vector<Received>& messages) {
  std::map<std::string, Received> out;
  for (const auto& m : messages) out[m.device] = m;
  return out;
}

}  // namespace

// lungplan-export --igtl: every found plan's target, trajectory, stages and needle poses reach a
// real OpenIGTLink server, each message's type, device name and numbers as the plan file has them.
TEST_F(Igtl, ExportSendsEveryPlanAsItsFileHasIt) {
  Receiver receiver;
  const auto r =
      test::run_tool("lungplan-export", "--config " + config_ + " --igtl 127.0.0.1:" + std::to_string(receiver.port()));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto& got = receiver.wait();
  EXPECT_EQ(got.size(), expected_messages());
  EXPECT_NE(r.err.find("sent " + std::to_string(expected_messages()) + " OpenIGTLink messages"), std::string::npos)
      << r.err;
  const auto devices = by_device(got);
  EXPECT_EQ(devices.size(), got.size()) << "device names repeat";
  for (std::size_t i = 0; i < plans_.size(); ++i) {
    check_plan(plans_[i], devices);
    check_poses(files_[i], plans_[i].id, devices);
  }
}

TEST_F(Igtl, ExportToNoServerFailsNamingIt) {
  // A port nothing listens on: a server socket made and closed.
  int port = 0;
  {
    auto s = igtl::ServerSocket::New();
    ASSERT_EQ(s->CreateServer(0), 0);
    port = s->GetServerPort();
    s->CloseSocket();
  }
  const auto r = test::run_tool("lungplan-export", "--config " + config_ + " --igtl 127.0.0.1:" + std::to_string(port));
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("127.0.0.1:" + std::to_string(port)), std::string::npos) << r.err;
  const auto bad = test::run_tool("lungplan-export", "--config " + config_ + " --igtl localhost");
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
  EXPECT_NE(bad.err.find("--igtl 'localhost' is not HOST:PORT"), std::string::npos) << bad.err;
}

namespace {

// `lungplan igtl-serve` on a free port, its ready line read; SIGTERM at the end.
class Server {
 public:
  explicit Server(const stdfs::path& workspace, std::vector<std::string> extra = {}) {
    int out[2];
    if (pipe(out) != 0) throw std::runtime_error("pipe");
    pid_ = fork();
    if (pid_ == 0) {
      dup2(out[1], 1);
      close(out[0]);
      const std::string bin = (test::bin_dir() / "lungplan").string(), ws = workspace.string();
      std::vector<std::string> args{bin, "igtl-serve", "--workspace", ws, "--port", "0"};
      args.insert(args.end(), extra.begin(), extra.end());
      std::vector<char*> argv;
      for (auto& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv(bin.c_str(), argv.data());
      _exit(127);
    }
    close(out[1]);
    FILE* f = fdopen(out[0], "r");
    char line[512] = {};
    if (!fgets(line, sizeof line, f)) throw std::runtime_error("igtl-serve said nothing");
    ready_ = line;
    fclose(f);
    port_ = std::stoi(ready_.substr(ready_.rfind(':') + 1));
  }
  ~Server() {
    if (pid_ > 0) stop();
  }
  int stop() {
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
  int port() const { return port_; }
  const std::string& ready() const { return ready_; }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
  std::string ready_;
};

igtl::ClientSocket::Pointer connect_to(int port) {
  auto s = igtl::ClientSocket::New();
  if (s->ConnectToServer("127.0.0.1", port) != 0) return nullptr;
  s->SetReceiveTimeout(10000);
  return s;
}

template <class M>
void query(igtl::ClientSocket& s, const std::string& device) {
  auto m = M::New();
  m->SetDeviceName(device.c_str());
  m->Pack();
  s.Send(m->GetPackPointer(), m->GetPackSize());
}

// Whether the server closed the connection (a read ends with nothing) within the timeout.
bool dropped(igtl::ClientSocket& s) {
  char c;
  return s.Receive(&c, 1) == 0;
}

}  // namespace

// igtl-serve answers each GET_* with the catalogue's messages, an unknown device with STATUS not
// found; a client sending garbage and one announcing a huge body are dropped while an open client
// and a new one are answered; SIGTERM ends it with 143.
// Long because it is one server's life, step by step, each step depending on the one before.
TEST_F(Igtl, ServeAnswersQueriesAndDropsHostileClients) {
  Server server(workspace());
  EXPECT_NE(server.ready().find("serving " + std::to_string(plans_.size()) + " plans"), std::string::npos)
      << server.ready();
  auto client = connect_to(server.port());
  ASSERT_TRUE(client);
  const planner::Plan& plan = plans_.front();
  const std::string p = igtlink::device_prefix(plan.id);

  query<igtl::GetPointMessage>(*client, p + ":target");
  auto point = receive(*client);
  ASSERT_TRUE(point);
  EXPECT_EQ(point->type, "POINT");
  EXPECT_EQ(point->device, p + ":target");
  ASSERT_EQ(point->points.size(), 1u);
  expect_near(point->points[0], ras(plan.target), "served target");

  query<igtl::GetTransformMessage>(*client, p + ":pose2");
  auto pose = receive(*client);
  ASSERT_TRUE(pose);
  EXPECT_EQ(pose->device, p + ":pose2");
  const auto& m = files_.front().at("stages").at("needle").at(2);
  EXPECT_NEAR(pose->matrix[0][3], -m[3].get<double>(), 0.01);
  EXPECT_NEAR(pose->matrix[2][3], m[11].get<double>(), 0.01);

  // No name: every POLYDATA, one per stage of every plan.
  std::size_t stages = 0;
  for (const auto& q : plans_) stages += q.stages().size();
  query<igtl::GetPolyDataMessage>(*client, "");
  std::map<std::string, Received> polys;
  for (std::size_t i = 0; i < stages; ++i) {
    auto r = receive(*client);
    ASSERT_TRUE(r) << "POLYDATA " << i << " of " << stages;
    polys[r->device] = *r;
  }
  EXPECT_EQ(polys.size(), stages);
  query<igtl::GetTrajectoryMessage>(*client, "no-such-plan:traj");
  auto missing = receive(*client);
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->type, "STATUS");
  EXPECT_EQ(missing->status, igtl::StatusMessage::STATUS_NOT_FOUND);

  // Garbage: 58 bytes that are no header.
  auto garbage = connect_to(server.port());
  ASSERT_TRUE(garbage);
  std::vector<char> junk(IGTL_HEADER_SIZE, char(0xAB));
  garbage->Send(junk.data(), int(junk.size()));
  EXPECT_TRUE(dropped(*garbage)) << "a client sending garbage is dropped";

  // A well-formed header (the library's C API) announcing a 1 TB body.
  auto greedy = connect_to(server.port());
  ASSERT_TRUE(greedy);
  igtl_header h{};
  h.version = 1;
  std::strncpy(h.name, "GET_POINT", sizeof h.name);
  std::strncpy(h.device_name, "x", sizeof h.device_name);
  h.body_size = igtl_uint64(1) << 40;
  igtl_header_convert_byte_order(&h);
  greedy->Send(&h, IGTL_HEADER_SIZE);
  EXPECT_TRUE(dropped(*greedy)) << "a client announcing a 1 TB body is dropped";

  // The open client and a new one are still answered.
  auto fresh = connect_to(server.port());
  for (auto* c : {client.GetPointer(), fresh.GetPointer()}) {
    ASSERT_NE(c, nullptr);
    query<igtl::GetStatusMessage>(*c, "");
    auto status = receive(*c);
    ASSERT_TRUE(status) << "the server stopped answering";
    EXPECT_EQ(status->status, igtl::StatusMessage::STATUS_OK);
  }
  EXPECT_EQ(server.stop(), 143);
}

namespace {

// A GET_STATUS from a socket bound to `source` (a loopback address of this machine): whether a
// STATUS came back, or the connection was closed without one.
bool status_from(const char* source, int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in from{}, to{};
  from.sin_family = to.sin_family = AF_INET;
  inet_pton(AF_INET, source, &from.sin_addr);
  inet_pton(AF_INET, "127.0.0.1", &to.sin_addr);
  to.sin_port = htons(std::uint16_t(port));
  timeval tv{5, 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  bool answered = false;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&from), sizeof from) == 0 &&
      ::connect(fd, reinterpret_cast<sockaddr*>(&to), sizeof to) == 0) {
    auto m = igtl::GetStatusMessage::New();
    m->SetDeviceName("");
    m->Pack();
    if (::send(fd, m->GetPackPointer(), std::size_t(m->GetPackSize()), MSG_NOSIGNAL) == ssize_t(m->GetPackSize())) {
      char head[IGTL_HEADER_SIZE];
      std::size_t got = 0;
      for (ssize_t n = 1; got < sizeof head && n > 0; got += std::size_t(std::max<ssize_t>(n, 0)))
        n = ::recv(fd, head + got, sizeof head - got, 0);
      answered = got == sizeof head && std::string(head + 2, 6) == "STATUS";
    }
  }
  ::close(fd);
  return answered;
}

}  // namespace

// --allow-peer: a client from another address is closed without an answer (and logged), one from
// the address allowed is answered; --max-clients 1: a second client at once is closed.
TEST_F(Igtl, ServeTakesOnlyTheAllowedPeersAndBoundsItsClients) {
  Server server(workspace(), {"--allow-peer", "127.0.0.2", "--max-clients", "1"});
  EXPECT_FALSE(status_from("127.0.0.1", server.port())) << "a peer not allowed is answered";
  EXPECT_TRUE(status_from("127.0.0.2", server.port())) << "the allowed peer is not answered";
  // One client held open (once the one before has gone); a second at once is closed.
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));
  const int held = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in from{}, to{};
  from.sin_family = to.sin_family = AF_INET;
  inet_pton(AF_INET, "127.0.0.2", &from.sin_addr);
  inet_pton(AF_INET, "127.0.0.1", &to.sin_addr);
  to.sin_port = htons(std::uint16_t(server.port()));
  ASSERT_EQ(::bind(held, reinterpret_cast<sockaddr*>(&from), sizeof from), 0);
  ASSERT_EQ(::connect(held, reinterpret_cast<sockaddr*>(&to), sizeof to), 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // accepted (the server polls each second)
  EXPECT_FALSE(status_from("127.0.0.2", server.port())) << "a client past --max-clients is answered";
  ::close(held);
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  EXPECT_TRUE(status_from("127.0.0.2", server.port())) << "the place is not freed when the client goes";
  EXPECT_EQ(server.stop(), 143);
}
