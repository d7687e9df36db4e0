// The first review page's screenshot, taken by headless Chromium over its DevTools pipe
// (--remote-debugging-pipe: JSON messages ending in a NUL byte, commands on the browser's fd 3,
// answers and events on its fd 4).
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <poll.h>
#include <spawn.h>

#include "core/fs.hpp"
#include "core/json.hpp"
#include "export/page.hpp"

extern char** environ;

namespace lungplan::exporter {

namespace stdfs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;

constexpr double kStartSeconds = 30;  // the browser answering its first command
constexpr double kReadySeconds = 60;  // the page saying it is ready (window.lungplanReady)
constexpr double kCallSeconds = 30;   // any other command
constexpr int kPollMs = 100;          // between asks whether the page is ready

std::string find_browser() {
  const char* env = std::getenv("LUNGPLAN_CHROMIUM");
  if (env && *env) return env;
  const char* path = std::getenv("PATH");
  for (std::string_view rest = path ? path : ""; !rest.empty();) {
    const auto colon = rest.find(':');
    const stdfs::path candidate = stdfs::path(std::string(rest.substr(0, colon))) / "chromium";
    if (access(candidate.c_str(), X_OK) == 0) return candidate.string();
    rest = colon == std::string_view::npos ? std::string_view() : rest.substr(colon + 1);
  }
  return {};
}

int from_base64(char c) {
  if (c >= 'A' && c <= 'Z') return c - 'A';
  if (c >= 'a' && c <= 'z') return c - 'a' + 26;
  if (c >= '0' && c <= '9') return c - '0' + 52;
  if (c == '+') return 62;
  if (c == '/') return 63;
  return -1;
}

// Standard base64 (padding and line breaks skipped); empty on a character outside it.
std::string decode_base64(std::string_view in) {
  std::string out;
  out.reserve(in.size() / 4 * 3);
  std::uint32_t acc = 0;
  int bits = 0;
  for (const char c : in) {
    if (c == '=' || c == '\n' || c == '\r') continue;
    const int v = from_base64(c);
    if (v < 0) return {};
    acc = (acc << 6) | std::uint32_t(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out.push_back(char((acc >> bits) & 0xFF));
    }
  }
  return out;
}

}  // namespace

// The browser's side of the conversation: numbered commands, answers matched by id, events
// (messages without an id) dropped.
class PageShot::Pipe {
 public:
  Pipe(int to_browser, int from_browser) : out_(to_browser), in_(from_browser) {}
  ~Pipe() {
    ::close(out_);
    ::close(in_);
  }
  Pipe(const Pipe&) = delete;
  Pipe& operator=(const Pipe&) = delete;

  // Writes to the browser; a browser gone away is an error (EPIPE), not a SIGPIPE that would end
  // this process: the signal is blocked while writing, and one it raised is taken back.
  void write_all(const std::string& text) const {
    sigset_t pipe_signal, old, pending;
    sigemptyset(&pipe_signal);
    sigaddset(&pipe_signal, SIGPIPE);
    sigpending(&pending);
    const bool was_pending = sigismember(&pending, SIGPIPE) == 1;
    pthread_sigmask(SIG_BLOCK, &pipe_signal, &old);
    bool broken = false;
    for (std::size_t done = 0; done < text.size() && !broken;) {
      const ssize_t n = ::write(out_, text.data() + done, text.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        broken = true;
        break;
      }
      done += std::size_t(n);
    }
    if (broken && !was_pending) {
      const timespec now{0, 0};
      sigtimedwait(&pipe_signal, nullptr, &now);
    }
    pthread_sigmask(SIG_SETMASK, &old, nullptr);
    if (broken) throw std::runtime_error("the browser's DevTools pipe closed");
  }

  // The command's result; throws std::runtime_error with the reason when there is none in time.
  json call(const std::string& method, const json& params, const std::string& session, double seconds) {
    json msg = {{"id", ++next_id_}, {"method", method}, {"params", params}};
    if (!session.empty()) msg["sessionId"] = session;
    std::string text = msg.dump();
    text.push_back('\0');
    write_all(text);
    const auto deadline =
        Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
    for (;;) {
      const json answer = next(deadline, method);
      if (answer.value("id", -1) != next_id_) continue;
      if (answer.contains("error"))
        throw std::runtime_error(method + " failed: " + answer["error"].value("message", std::string("?")));
      return answer.value("result", json::object());
    }
  }

 private:
  json next(Clock::time_point deadline, const std::string& waiting_for) {
    for (;;) {
      const auto nul = buffer_.find('\0');
      if (nul != std::string::npos) {
        json j = json::parse(buffer_.substr(0, nul), nullptr, false);
        buffer_.erase(0, nul + 1);
        if (!j.is_discarded()) return j;
        continue;
      }
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
      if (left <= 0) throw std::runtime_error("no answer to " + waiting_for + " in time");
      pollfd p{in_, POLLIN, 0};
      const int r = ::poll(&p, 1, int(left));
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) continue;
      char chunk[1 << 16];
      const ssize_t n = ::read(in_, chunk, sizeof chunk);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) throw std::runtime_error("the browser closed its DevTools pipe");
      buffer_.append(chunk, std::size_t(n));
    }
  }

  int out_, in_;
  int next_id_ = 0;
  std::string buffer_;
};

PageShot::PageShot() {
  const std::string browser = find_browser();
  if (browser.empty()) {
    why_ = "chromium is not on PATH";
    return;
  }
  int to_browser[2], from_browser[2];
  if (::pipe2(to_browser, O_CLOEXEC) != 0) {
    why_ = std::string("no pipe for chromium: ") + std::strerror(errno);
    return;
  }
  if (::pipe2(from_browser, O_CLOEXEC) != 0) {
    ::close(to_browser[0]);
    ::close(to_browser[1]);
    why_ = std::string("no pipe for chromium: ") + std::strerror(errno);
    return;
  }
  profile_ = fs::temp_sibling(stdfs::temp_directory_path() / "lungplan-chromium-profile");
  std::vector<std::string> args{"timeout",
                                "300",
                                browser,
                                "--headless=new",
                                "--no-sandbox",
                                "--disable-gpu",
                                "--use-angle=swiftshader",
                                "--enable-unsafe-swiftshader",
                                "--remote-debugging-pipe",
                                "--hide-scrollbars",
                                "--window-size=1280,800",
                                "--user-data-dir=" + profile_.string(),
                                "about:blank"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_adddup2(&actions, to_browser[0], 3);  // dup2 clears close-on-exec
  posix_spawn_file_actions_adddup2(&actions, from_browser[1], 4);
  pid_t pid = 0;
  const int rc = posix_spawnp(&pid, "timeout", &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  ::close(to_browser[0]);
  ::close(from_browser[1]);
  if (rc != 0) {
    ::close(to_browser[1]);
    ::close(from_browser[0]);
    why_ = std::string("could not start chromium: ") + std::strerror(rc);
    return;
  }
  pid_ = pid;
  pipe_ = std::make_unique<Pipe>(to_browser[1], from_browser[0]);
}

void PageShot::open(const stdfs::path& html, const stdfs::path& png) {
  if (!pipe_) return;
  try {
    const json target = pipe_->call("Target.createTarget", {{"url", "about:blank"}}, "", kStartSeconds);
    session_ = pipe_
                   ->call("Target.attachToTarget", {{"targetId", target.value("targetId", "")}, {"flatten", true}}, "",
                          kCallSeconds)
                   .value("sessionId", "");
    pipe_->call("Emulation.setDeviceMetricsOverride",
                {{"width", 1280}, {"height", 800}, {"deviceScaleFactor", 1}, {"mobile", false}}, session_,
                kCallSeconds);
    pipe_->call("Page.navigate", {{"url", "file://" + stdfs::absolute(html).string()}}, session_, kCallSeconds);
    png_ = png;
  } catch (const std::exception& e) {
    why_ = std::string("chromium: ") + e.what();
    stop();
  }
}

bool PageShot::finish(std::string& why) {
  if (!pipe_ || png_.empty()) {
    why = why_.empty() ? "no page was opened" : why_;
    stop();
    return false;
  }
  bool ok = false;
  try {
    const auto deadline =
        Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(kReadySeconds));
    bool ready = false;
    while (!ready && Clock::now() < deadline) {
      const json r =
          pipe_->call("Runtime.evaluate", {{"expression", "window.lungplanReady === true"}, {"returnByValue", true}},
                      session_, kCallSeconds);
      ready = r.contains("result") && r["result"].value("value", false);
      if (!ready) std::this_thread::sleep_for(std::chrono::milliseconds(kPollMs));
    }
    if (!ready) throw std::runtime_error("the page did not say it was ready within 60 s");
    const json shot = pipe_->call("Page.captureScreenshot", {{"format", "png"}}, session_, kCallSeconds);
    const std::string png = decode_base64(shot.value("data", ""));
    if (png.size() < 8 || png.compare(1, 3, "PNG") != 0) throw std::runtime_error("the screenshot is not a PNG");
    fs::AtomicFile out(png_);
    {
      std::ofstream f(out.path(), std::ios::binary);
      f.write(png.data(), std::streamsize(png.size()));
      if (!f) throw std::runtime_error("could not write " + out.path().string());
    }
    out.commit();
    ok = true;
  } catch (const std::exception& e) {
    why = std::string("chromium: ") + e.what();
  }
  if (ok) {
    try {
      pipe_->call("Browser.close", json::object(), "", kCallSeconds);
    } catch (const std::exception&) {  // it goes either way: stop() below
    }
  }
  stop();
  return ok;
}

void PageShot::stop() {
  pipe_.reset();  // closing the pipe ends the browser
  if (pid_ >= 0) {
    int status = 0;
    const auto deadline = Clock::now() + std::chrono::seconds(5);
    while (waitpid(pid_t(pid_), &status, WNOHANG) == 0) {
      if (Clock::now() > deadline) {
        kill(pid_t(pid_), SIGTERM);  // `timeout` passes it on to the browser
        waitpid(pid_t(pid_), &status, 0);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    pid_ = -1;
  }
  if (!profile_.empty()) {
    std::error_code ec;
    stdfs::remove_all(profile_, ec);
    profile_.clear();
  }
}

PageShot::~PageShot() { stop(); }

}  // namespace lungplan::exporter
