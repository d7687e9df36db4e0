#include "serve/http.hpp"

#include <signal.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include <httplib.h>
#include <pthread.h>

#include "core/error.hpp"
#include "core/fs.hpp"
#include "export/page.hpp"
#include "serve/access.hpp"

namespace lungplan::serve {

namespace assets {
extern const char* const index_html;
extern const char* const station_js;
extern const char* const station_css;
}  // namespace assets

namespace {

// How often a plan's event stream says it is alive (s): a client gone is noticed at the next one,
// and its planning ends there.
constexpr auto kBeat = std::chrono::milliseconds(200);

void reply_json(httplib::Response& res, const json& j, int status = 200) {
  res.status = status;
  // A message may quote a client's bytes that are not UTF-8: replaced, not thrown on.
  res.set_content(j.dump(-1, ' ', false, json::error_handler_t::replace), "application/json");
}

void reply_error(httplib::Response& res, int status, const std::string& message) {
  reply_json(res, {{"error", message}}, status);
}

// Every handler's faults as answers: a BadRequest as its 4xx, a full disk as 507 (Insufficient
// Storage), an input error as 400, anything else as 500 naming it; the server never dies of a
// request.
template <class F>
httplib::Server::Handler guarded(F f) {
  return [f](const httplib::Request& req, httplib::Response& res) {
    try {
      f(req, res);
    } catch (const BadRequest& e) {
      reply_error(res, e.status, e.message);
    } catch (const NoSpace& e) {
      reply_error(res, 507, e.full_message());
    } catch (const Error& e) {
      reply_error(res, e.code() == ExitCode::input || e.code() == ExitCode::usage ? 400 : 500, e.what());
    } catch (const std::exception& e) {
      reply_error(res, 500, std::string("internal error: ") + e.what());
    }
  };
}

double query_number(const httplib::Request& req, const std::string& key, double fallback) {
  if (!req.has_param(key.c_str())) return fallback;
  const std::string v = req.get_param_value(key.c_str());
  char* end = nullptr;
  const double x = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0' || !std::isfinite(x)) throw BadRequest{400, "parameter '" + key + "': not a number"};
  return x;
}

// The stream's query parameters as the POST body's keys: target=x,y,z, frame, time_limit, seed,
// first_only, id, robot.
std::string stream_body(const httplib::Request& req) {
  json j = json::object();
  if (req.has_param("target")) {
    json t = json::array();
    const std::string s = req.get_param_value("target");
    std::size_t at = 0;
    for (int c = 0; c < 3; ++c) {
      const std::size_t comma = s.find(',', at);
      const std::string part = s.substr(at, comma == std::string::npos ? std::string::npos : comma - at);
      char* end = nullptr;
      const double x = std::strtod(part.c_str(), &end);
      if (part.empty() || *end != '\0') throw BadRequest{400, "parameter 'target': x,y,z in mm expected"};
      t.push_back(x);
      if (comma == std::string::npos) {
        if (c != 2) throw BadRequest{400, "parameter 'target': x,y,z in mm expected"};
        break;
      }
      at = comma + 1;
      if (c == 2) throw BadRequest{400, "parameter 'target': x,y,z in mm expected"};
    }
    j["target"] = t;
  }
  for (const char* k : {"frame", "id", "robot"})
    if (req.has_param(k)) j[k] = req.get_param_value(k);
  if (req.has_param("time_limit")) j["time_limit"] = query_number(req, "time_limit", 0);
  if (req.has_param("seed")) j["seed"] = std::int64_t(query_number(req, "seed", 0));
  if (req.has_param("first_only")) j["first_only"] = req.get_param_value("first_only") == "true";
  for (const auto& [k, v] : req.params)
    if (!j.contains(k) && k != "token") throw BadRequest{400, "unknown parameter '" + k + "'"};
  return j.dump();
}

// A plan's event stream: "plan" events as the search keeps better plans, then "done" with the
// plan file (or "failure" with the error); comments in between, whose failed write (the client gone) ends the
// planning.
class PlanStream {
 public:
  PlanStream(Station& station, PlanQuery query) : station_(station), query_(std::move(query)) {}

  bool run(httplib::DataSink& sink) {
    sink_ = &sink;
    std::thread beat([this] {
      std::unique_lock<std::mutex> lock(mutex_);
      while (!finished_) {
        if (wake_.wait_for(lock, kBeat, [this] { return finished_; })) break;
        write_locked(": beat\n\n");
      }
    });
    try {
      const json plan = station_.plan(
          query_, [this](const json& p) { send("plan", p); }, &cancel_);
      send("done", plan);
    } catch (const BadRequest& e) {
      send("failure", {{"error", e.message}});
    } catch (const std::exception& e) {
      send("failure", {{"error", e.what()}});
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      finished_ = true;
    }
    wake_.notify_all();
    beat.join();
    if (open_) sink.done();
    return open_;
  }

 private:
  void send(const std::string& event, const json& data) {
    std::lock_guard<std::mutex> lock(mutex_);
    write_locked("event: " + event + "\ndata: " + data.dump(-1, ' ', false, json::error_handler_t::replace) + "\n\n");
  }
  void write_locked(const std::string& text) {
    if (!open_) return;
    if (!sink_->write(text.data(), text.size())) open_ = false, cancel_ = true;
  }

  Station& station_;
  PlanQuery query_;
  httplib::DataSink* sink_ = nullptr;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool finished_ = false, open_ = true;
  std::atomic<bool> cancel_{false};
};

struct Three {
  std::string core, module, orbit;
};

void add_page(httplib::Server& svr, const Three& three) {
  svr.Get("/", [](const httplib::Request&, httplib::Response& res) {
    res.set_content(assets::index_html, "text/html; charset=utf-8");
  });
  svr.Get("/favicon.ico", [](const httplib::Request&, httplib::Response& res) { res.status = 204; });
  svr.Get("/station.js", [](const httplib::Request&, httplib::Response& res) {
    res.set_content(assets::station_js, "text/javascript");
  });
  svr.Get("/station.css",
          [](const httplib::Request&, httplib::Response& res) { res.set_content(assets::station_css, "text/css"); });
  const auto js = [](const std::string& text) {
    return [&text](const httplib::Request&, httplib::Response& res) { res.set_content(text, "text/javascript"); };
  };
  svr.Get("/three/three.core.js", js(three.core));
  svr.Get("/three/three.module.js", js(three.module));
  svr.Get("/three/OrbitControls.js", js(three.orbit));
}

void add_api(httplib::Server& svr, Station& st) {
  svr.Get("/api/workspace",
          guarded([&st](const httplib::Request&, httplib::Response& res) { reply_json(res, st.workspace()); }));
  svr.Get(R"(/api/slice/([a-z]+)/(-?\d+))", guarded([&st](const httplib::Request& req, httplib::Response& res) {
            const std::string index = req.matches[2];
            if (index.size() > 9) throw BadRequest{404, "slice " + index + " is outside the view"};
            const Slice s = st.slice(req.matches[1], std::stoll(index), query_number(req, "level", -600),
                                     query_number(req, "window", 1500));
            res.set_header("X-Width", std::to_string(s.width));
            res.set_header("X-Height", std::to_string(s.height));
            res.set_content(std::string(s.bytes.begin(), s.bytes.end()), "application/octet-stream");
          }));
  svr.Get(R"(/api/mesh/([a-z]+))", guarded([&st](const httplib::Request& req, httplib::Response& res) {
            res.set_content(st.mesh(req.matches[1]), "application/octet-stream");
          }));
  svr.Get(R"(/api/volume/([a-z]+))", guarded([&st](const httplib::Request& req, httplib::Response& res) {
            const auto path = st.volume_file(req.matches[1]);
            res.set_header("Content-Disposition", "attachment; filename=\"" + path.filename().string() + "\"");
            res.set_content(fs::read_text(path), "application/gzip");
          }));
  svr.Post("/api/plan", guarded([&st](const httplib::Request& req, httplib::Response& res) {
             reply_json(res, st.plan(parse_plan_query(req.body)));
           }));
  svr.Get("/api/plan/stream", guarded([&st](const httplib::Request& req, httplib::Response& res) {
            auto stream = std::make_shared<PlanStream>(st, parse_plan_query(stream_body(req)));
            res.set_header("Cache-Control", "no-cache");
            res.set_chunked_content_provider(
                "text/event-stream", [stream](std::size_t, httplib::DataSink& sink) { return stream->run(sink); });
          }));
  svr.Get(R"(/api/plan/([A-Za-z0-9_.-]+))", guarded([&st](const httplib::Request& req, httplib::Response& res) {
            reply_json(res, st.plan_file(req.matches[1]));
          }));
  svr.Get("/api/plans",
          guarded([&st](const httplib::Request&, httplib::Response& res) { reply_json(res, st.plans()); }));
  svr.Post("/api/save", guarded([&st](const httplib::Request& req, httplib::Response& res) {
             std::vector<std::string> ids;
             if (!req.body.empty()) {
               json j;
               try {
                 j = json::parse(req.body);
               } catch (const json::parse_error& e) {
                 throw BadRequest{400, std::string("the body is not JSON: ") + e.what()};
               }
               if (!j.is_object() || (j.contains("ids") && !j["ids"].is_array()))
                 throw BadRequest{400, "the body must be {\"ids\": [plan ids]} or empty (every plan)"};
               for (const auto& id : j.value("ids", json::array())) {
                 if (!id.is_string()) throw BadRequest{400, "key 'ids': plan ids (strings) expected"};
                 ids.push_back(id.get<std::string>());
               }
             }
             reply_json(res, st.save(ids));
           }));
}

std::optional<std::string> header(const httplib::Request& req, const char* name) {
  if (!req.has_header(name)) return std::nullopt;
  return req.get_header_value(name);
}

RequestFacts facts_of(const httplib::Request& req) {
  RequestFacts f;
  f.method = req.method;
  f.path = req.path;
  f.host = header(req, "Host");
  f.origin = header(req, "Origin");
  f.sec_fetch_site = header(req, "Sec-Fetch-Site");
  f.sec_fetch_mode = header(req, "Sec-Fetch-Mode");
  f.content_type = header(req, "Content-Type");
  f.cookie = header(req, "Cookie");
  f.authorization = header(req, "Authorization");
  if (req.has_param("token")) f.query_token = req.get_param_value("token");
  return f;
}

// Every request passes check_request first (serve/access.hpp); a refusal is answered with its
// status and reason, logged on stderr, and nothing else is done. Every answer also tells the
// browser not to frame the page, sniff types or send the address (with its token) on.
void guard(httplib::Server& svr, const AccessPolicy& policy) {
  svr.set_pre_routing_handler([policy](const httplib::Request& req, httplib::Response& res) {
    res.set_header("X-Content-Type-Options", "nosniff");
    res.set_header("X-Frame-Options", "DENY");
    res.set_header("Content-Security-Policy", "frame-ancestors 'none'");
    res.set_header("Referrer-Policy", "no-referrer");
    res.set_header("Cache-Control", "no-store");
    const Verdict v = check_request(policy, facts_of(req));
    if (v.status == 0) {
      if (v.set_cookie) res.set_header("Set-Cookie", token_cookie(policy));
      return httplib::Server::HandlerResponse::Unhandled;
    }
    static std::mutex log;
    {
      const std::lock_guard<std::mutex> lock(log);
      std::cerr << "lungplan serve: refused " << req.method << " " << req.path << " from " << req.remote_addr << ": "
                << v.status << " " << v.why << std::endl;
    }
    if (v.status == 401) res.set_header("WWW-Authenticate", "Bearer");
    reply_error(res, v.status, v.why);
    return httplib::Server::HandlerResponse::Handled;
  });
}

bool tls_wanted(const ServeOptions& o) { return !o.tls_cert.empty() || !o.tls_key.empty(); }

}  // namespace

std::vector<std::string> check_options(const ServeOptions& o) {
  std::vector<std::string> warnings;
  if (!o.tls_cert.empty() != !o.tls_key.empty())
    throw_usage("--tls-cert and --tls-key go together: the certificate and its private key (PEM files)");
  for (const auto* f : {&o.tls_cert, &o.tls_key})
    if (!f->empty() && !std::filesystem::is_regular_file(*f)) throw_usage("'" + *f + "': no such file (TLS)");
  if (o.no_token && !o.token_file.empty()) throw_usage("--no-token and --token-file contradict each other");
  if (!o.token_file.empty()) (void)read_token_file(o.token_file);
  if (o.no_token) {
    if (!is_loopback(o.host))
      throw_usage("--no-token is refused with --host " + o.host +
                  ": beyond loopback anyone on the network could read the patient's CT and change the plans");
    warnings.push_back(
        "--no-token: any program on this machine can read the patient's data and change the plans "
        "(web pages still cannot: the Host and Origin checks hold)");
  }
  if (!is_loopback(o.host) && o.tls_cert.empty())
    warnings.push_back("listening on " + o.host +
                       " without TLS: the CT, the masks, the plans and the token cross the network in clear; give "
                       "--tls-cert and --tls-key");
  return warnings;
}

namespace {

// The server, over TLS when asked, with its pool of request threads, its limits and its error
// replies (JSON, as every other answer).
std::unique_ptr<httplib::Server> make_server(const ServeOptions& options, bool tls) {
  std::unique_ptr<httplib::Server> server;
  if (tls) {
    server = std::make_unique<httplib::SSLServer>(options.tls_cert.c_str(), options.tls_key.c_str());
    if (!server->is_valid())
      throw_usage("--tls-cert '" + options.tls_cert + "' and --tls-key '" + options.tls_key +
                  "': not a PEM certificate and its private key");
  } else {
    server = std::make_unique<httplib::Server>();
  }
  const int threads = options.http_threads;
  server->new_task_queue = [threads] { return new httplib::ThreadPool(std::size_t(threads)); };
  server->set_payload_max_length(options.max_body);
  server->set_read_timeout(10, 0);
  server->set_write_timeout(10, 0);
  server->set_error_handler([](const httplib::Request& req, httplib::Response& res) {
    if (!res.body.empty()) return;
    const std::string what = res.status == 404   ? "no such path '" + req.path + "'"
                             : res.status == 413 ? "the request body is too large"
                             : res.status == 405 ? "method not allowed on '" + req.path + "'"
                                                 : "bad request";
    reply_error(res, res.status, what);
  });
  return server;
}

// Binds the address; the port bound (any free one for port 0).
int bind_port(httplib::Server& svr, const ServeOptions& options) {
  int port = options.port;
  if (port == 0)
    port = svr.bind_to_any_port(options.host);
  else if (!svr.bind_to_port(options.host, port))
    port = -1;
  if (port <= 0)
    throw_internal("cannot listen on " + options.host + ":" + std::to_string(options.port) +
                   " (in use, or not an address of this machine)");
  return port;
}

}  // namespace

int serve(Station& station, const ServeOptions& options, std::ostream& out) {
  (void)check_options(options);  // the tool printed its warnings before loading the workspace
  std::string why;
  const auto three = exporter::find_three(why);
  if (!three) throw_usage(why);
  const Three js{three->core, three->module, three->orbit_controls};
  // SIGINT and SIGTERM go to the thread that waits for them (every thread started from here
  // inherits the mask), which stops the server; a client gone mid-write is not a signal.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  signal(SIGPIPE, SIG_IGN);

  const bool tls = tls_wanted(options);
  const std::unique_ptr<httplib::Server> server = make_server(options, tls);
  httplib::Server& svr = *server;
  add_page(svr, js);
  add_api(svr, station);
  const int port = bind_port(svr, options);
  AccessPolicy policy;
  policy.token = options.no_token             ? std::string()
                 : options.token_file.empty() ? random_token()
                                              : read_token_file(options.token_file);
  policy.bound_host = options.host;
  policy.port = port;
  policy.allowed_hosts = options.allowed_hosts;
  policy.tls = tls;
  guard(svr, policy);
  std::atomic<int> signal_number{0};
  std::atomic<bool> listen_ended{false};
  std::thread waiter([&] {
    int sig = 0;
    sigwait(&stop_signals, &sig);
    signal_number = sig;
    // httplib's stop() does nothing before listen_after_bind() has marked the server running: a
    // signal that came just after the ready line would be lost, and the server would run on.
    while (!svr.is_running() && !listen_ended.load()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    svr.stop();
  });
  const std::string shown = options.host.find(':') != std::string::npos ? "[" + options.host + "]" : options.host;
  out << "lungplan serve: listening on " << (tls ? "https" : "http") << "://" << shown << ":" << port << "/"
      << (policy.token.empty() ? "" : "?token=" + policy.token) << std::endl;
  svr.listen_after_bind();
  listen_ended = true;
  if (signal_number.load() == 0) pthread_kill(waiter.native_handle(), SIGTERM);  // it stopped by itself
  waiter.join();
  return 128 + signal_number.load();
}

}  // namespace lungplan::serve
