#pragma once
// `lungplan serve`'s HTTP side (cpp-httplib, Debian's libcpp-httplib-dev): the page, its assets and
// three.js, and the API over a Station (docs/serve.md).
#include <cstddef>
#include <iosfwd>
#include <string>
#include <vector>

#include "serve/station.hpp"

namespace lungplan::serve {

struct ServeOptions {
  std::string host = "127.0.0.1";
  int port = 8080;                         // 0: any free one (the ready line says which)
  std::size_t max_body = 1 << 20;          // a request body over this is refused (413)
  int http_threads = 24;                   // requests served at once (plans, slices, meshes)
  std::string token_file;                  // --token-file: the token to ask for; "" = a random one
  bool no_token = false;                   // --no-token: none asked (refused beyond loopback)
  std::vector<std::string> allowed_hosts;  // --allow-host: more names the station is reached by
  std::string tls_cert, tls_key;           // --tls-cert, --tls-key: HTTPS (PEM files)
};

// The options checked together before anything is loaded: a usage error (exit 2) for --no-token
// beyond loopback, a certificate without its key (or the other way round), a token file that
// cannot be read. Returns the warnings to print (no token on loopback; the CT in clear beyond it).
std::vector<std::string> check_options(const ServeOptions& options);

// Serves until SIGINT or SIGTERM; prints "lungplan serve: listening on http://HOST:PORT/?token=T"
// (https with a certificate; no query with --no-token) to `out` when ready, and each refused
// request on stderr. Returns 128 + the signal that ended it (130, 143). An address that cannot be
// bound is an environment error (exit 1) naming it.
int serve(Station& station, const ServeOptions& options, std::ostream& out);

}  // namespace lungplan::serve
