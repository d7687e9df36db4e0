#pragma once
// Who may ask `lungplan serve` anything (docs/serve.md, "Security"): a request must come through a
// name of this station (the Host header: DNS rebinding is refused), from the station's own page or
// a program, not from another site's (Origin, Sec-Fetch-Site), and carry the station's token (a
// cookie set by the page's first visit, `Authorization: Bearer`, or `?token=`). A POST must say
// its body is JSON, which no plain form or "simple" cross-site request can. No HTTP library here:
// the checks are over the request's header values, so that they are tested alone.
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace lungplan::serve {

struct AccessPolicy {
  std::string token;                       // "" only with --no-token (loopback alone)
  std::string bound_host;                  // the address listened on (--host)
  int port = 0;                            // the port listened on: the cookie's name carries it
  std::vector<std::string> allowed_hosts;  // --allow-host: more names the station is reached by
  bool tls = false;
};

// What the checks read of one request (an absent header is nullopt).
struct RequestFacts {
  std::string method, path;
  std::optional<std::string> host, origin, sec_fetch_site, sec_fetch_mode, content_type, cookie, authorization,
      query_token;
};

struct Verdict {
  int status = 0;           // 0: let it through; else the HTTP status to answer (401, 403, 415)
  std::string why;          // for the answer and the station's log
  bool set_cookie = false;  // the token came in the query: the page keeps it as a cookie
};

Verdict check_request(const AccessPolicy& policy, const RequestFacts& request);

// The cookie the page keeps the token in (HttpOnly, SameSite=Strict, Secure under TLS).
std::string token_cookie_name(const AccessPolicy& policy);
std::string token_cookie(const AccessPolicy& policy);

// Equal, in a time that depends on the length of `expected` only, never on where they differ.
bool same_token(std::string_view expected, std::string_view given);
// 32 bytes from the OS's CSPRNG (getrandom), as 64 hex digits.
std::string random_token();
// The token in file `path` (its first line, trimmed): a usage error naming the file when it cannot
// be read or is shorter than 16 characters or not printable ASCII.
std::string read_token_file(const std::string& path);

// 127.0.0.0/8, ::1 or localhost.
bool is_loopback(std::string_view host);
// The host part of a Host header or an Origin's authority ("[::1]:8080" -> "::1"), lower case.
std::string host_name(std::string_view authority);

}  // namespace lungplan::serve
