#include "serve/access.hpp"

#include <sys/random.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <fstream>

#include <arpa/inet.h>

#include "core/error.hpp"

namespace lungplan::serve {

namespace {

std::string lower(std::string_view s) {
  std::string out(s);
  std::transform(out.begin(), out.end(), out.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return out;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r' || s.back() == '\n'))
    s.remove_suffix(1);
  return s;
}

bool is_ip_literal(const std::string& name) {
  std::array<unsigned char, 16> buf{};
  return inet_pton(AF_INET, name.c_str(), buf.data()) == 1 || inet_pton(AF_INET6, name.c_str(), buf.data()) == 1;
}

bool is_wildcard(std::string_view host) { return host.empty() || host == "0.0.0.0" || host == "::"; }

// Whether the station is reached by that name: its bound address, a loopback name when it listens
// on loopback (or everywhere), a name given by --allow-host, or any address literal when it listens
// everywhere (an address is no DNS name, so no rebinding goes through it).
bool known_host(const AccessPolicy& policy, const std::string& name) {
  const std::string bound = lower(policy.bound_host);
  if (name == bound) return true;
  if (is_loopback(name) && (is_loopback(bound) || is_wildcard(bound))) return true;
  for (const auto& h : policy.allowed_hosts)
    if (lower(h) == name) return true;
  return is_wildcard(bound) && is_ip_literal(name);
}

// The value of cookie `name` in a Cookie header ("a=1; b=2").
std::optional<std::string> cookie_value(std::string_view header, const std::string& name) {
  while (!header.empty()) {
    const std::size_t semi = header.find(';');
    const std::string_view part = trim(header.substr(0, semi));
    const std::size_t eq = part.find('=');
    if (eq != std::string_view::npos && trim(part.substr(0, eq)) == name) return std::string(trim(part.substr(eq + 1)));
    if (semi == std::string_view::npos) break;
    header.remove_prefix(semi + 1);
  }
  return std::nullopt;
}

Verdict refuse(int status, std::string why) { return {status, std::move(why), false}; }

Verdict check_site(const AccessPolicy& policy, const RequestFacts& r) {
  if (r.origin) {
    const std::string scheme = policy.tls ? "https://" : "http://";
    if (lower(*r.origin) != scheme + lower(trim(*r.host)))
      return refuse(403, "Origin '" + *r.origin + "' is another site's, not this station's page");
  }
  if (r.sec_fetch_site && *r.sec_fetch_site != "same-origin" && *r.sec_fetch_site != "none") {
    // A link to the page from elsewhere (a chat, a mail) may open it; it still needs the token.
    const bool navigation = r.method == "GET" && r.path == "/" && r.sec_fetch_mode && *r.sec_fetch_mode == "navigate";
    if (!navigation) return refuse(403, "a request from another site (Sec-Fetch-Site: " + *r.sec_fetch_site + ")");
  }
  return {};
}

Verdict check_token(const AccessPolicy& policy, const RequestFacts& r) {
  if (policy.token.empty() || (r.method == "GET" && r.path == "/favicon.ico")) return {};
  bool given = false;
  if (r.query_token) {
    if (same_token(policy.token, *r.query_token)) return {0, "", true};
    given = true;
  }
  if (r.authorization) {
    const std::string_view a = trim(*r.authorization);
    if (a.size() > 7 && lower(a.substr(0, 7)) == "bearer ") {
      if (same_token(policy.token, trim(a.substr(7)))) return {};
      given = true;
    }
  }
  if (r.cookie)
    if (const auto c = cookie_value(*r.cookie, token_cookie_name(policy))) {
      if (same_token(policy.token, *c)) return {};
      given = true;
    }
  return refuse(401, given ? "the token is not this station's"
                           : "no token: open the address lungplan serve printed (it ends in ?token=...), or send "
                             "'Authorization: Bearer TOKEN'");
}

}  // namespace

bool is_loopback(std::string_view host) {
  const std::string h = lower(host);
  if (h == "localhost" || h == "::1") return true;
  std::array<unsigned char, 4> v4{};
  return inet_pton(AF_INET, h.c_str(), v4.data()) == 1 && v4[0] == 127;
}

std::string host_name(std::string_view authority) {
  authority = trim(authority);
  if (!authority.empty() && authority.front() == '[') {
    const std::size_t close = authority.find(']');
    return lower(authority.substr(1, close == std::string_view::npos ? std::string_view::npos : close - 1));
  }
  const std::size_t colon = authority.find(':');
  // More than one colon: a bare IPv6 address, no port.
  if (colon != std::string_view::npos && authority.find(':', colon + 1) == std::string_view::npos)
    authority = authority.substr(0, colon);
  return lower(authority);
}

Verdict check_request(const AccessPolicy& policy, const RequestFacts& r) {
  if (r.method != "GET" && r.method != "HEAD" && r.method != "POST")
    return refuse(405, "method " + r.method + " is not answered here");
  if (!r.host || trim(*r.host).empty()) return refuse(403, "no Host header");
  if (const std::string name = host_name(*r.host); !known_host(policy, name))
    return refuse(403, "Host '" + name +
                           "' is not a name of this station (a DNS rebinding?); lungplan serve --allow-host " + name +
                           " allows it");
  if (Verdict v = check_site(policy, r); v.status) return v;
  Verdict token = check_token(policy, r);
  if (token.status) return token;
  if (r.method == "POST") {
    const std::string_view type =
        r.content_type ? trim(std::string_view(*r.content_type).substr(0, std::string_view(*r.content_type).find(';')))
                       : std::string_view();
    if (lower(type) != "application/json")
      return refuse(415, "a POST's body must be sent as Content-Type: application/json" +
                             (r.content_type ? " (not '" + *r.content_type + "')" : std::string(" (none was given)")));
  }
  return token;
}

std::string token_cookie_name(const AccessPolicy& policy) { return "lungplan_token_" + std::to_string(policy.port); }

std::string token_cookie(const AccessPolicy& policy) {
  return token_cookie_name(policy) + "=" + policy.token + "; Path=/; HttpOnly; SameSite=Strict" +
         (policy.tls ? "; Secure" : "");
}

bool same_token(std::string_view expected, std::string_view given) {
  // Every byte of `expected` is compared, whatever the others are; only the lengths (which the
  // client knows) decide anything before the end.
  volatile unsigned char diff = expected.size() == given.size() ? 0 : 1;
  for (std::size_t i = 0; i < expected.size(); ++i) {
    const unsigned char g = i < given.size() ? static_cast<unsigned char>(given[i]) : 0;
    diff = static_cast<unsigned char>(diff | (static_cast<unsigned char>(expected[i]) ^ g));
  }
  return diff == 0 && !expected.empty();
}

std::string random_token() {
  std::array<unsigned char, 32> bytes{};
  std::size_t got = 0;
  while (got < bytes.size()) {
    const ssize_t n = getrandom(bytes.data() + got, bytes.size() - got, 0);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw_internal(std::string("cannot draw a token from the OS's random source: ") + std::strerror(errno));
    }
    got += std::size_t(n);
  }
  static const char* const hex = "0123456789abcdef";
  std::string out;
  for (unsigned char b : bytes) out += hex[b >> 4], out += hex[b & 15];
  return out;
}

std::string read_token_file(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  if (!in || !std::getline(in, line)) throw_usage("--token-file '" + path + "': cannot be read, or is empty");
  const std::string token(trim(line));
  if (token.size() < 16) throw_usage("--token-file '" + path + "': a token needs at least 16 characters");
  if (!std::all_of(token.begin(), token.end(), [](unsigned char c) { return c > 32 && c < 127 && c != ';'; }))
    throw_usage("--token-file '" + path + "': the token must be printable ASCII without spaces or ';'");
  return token;
}

}  // namespace lungplan::serve
