#pragma once
// `lungplan serve`'s HTTP side (cpp-httplib, Debian's libcpp-httplib-dev): the page, its assets and
// three.js, and the API over a Station (docs/serve.md).
#include <cstddef>
#include <iosfwd>
#include <string>

#include "serve/station.hpp"

namespace lungplan::serve {

struct ServeOptions {
  std::string host = "127.0.0.1";
  int port = 8080;                 // 0: any free one (the ready line says which)
  std::size_t max_body = 1 << 20;  // a request body over this is refused (413)
  int http_threads = 24;           // requests served at once (plans, slices, meshes)
};

// Serves until SIGINT or SIGTERM; prints "lungplan serve: listening on http://HOST:PORT/" to
// `out` when ready. Returns 128 + the signal that ended it (130, 143). An address that cannot be
// bound is an environment error (exit 1) naming it.
int serve(Station& station, const ServeOptions& options, std::ostream& out);

}  // namespace lungplan::serve
