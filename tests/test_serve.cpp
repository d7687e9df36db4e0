// lungplan serve's request checks (serve/access.hpp) and request parsing, without a server: the
// running server is tested in tests/serve/ (security.py, cross_site.py, hostile.py, page.py).
#include <set>

#include <gtest/gtest.h>

#include "core/error.hpp"
#include "helpers.hpp"
#include "serve/access.hpp"
#include "serve/station.hpp"

using namespace lungplan;
using namespace lungplan::serve;

namespace {

AccessPolicy policy() {
  AccessPolicy p;
  p.token = "0123456789abcdef0123456789abcdef";
  p.bound_host = "127.0.0.1";
  p.port = 8080;
  return p;
}

RequestFacts with_token(std::string method = "GET", std::string path = "/api/workspace") {
  RequestFacts r;
  r.method = std::move(method);
  r.path = std::move(path);
  r.host = "127.0.0.1:8080";
  r.authorization = "Bearer " + policy().token;
  if (r.method == "POST") r.content_type = "application/json";
  return r;
}

}  // namespace

TEST(ServeAccess, TheTokenIsAskedEveryWayAndOnlyTheRightOnePasses) {
  const AccessPolicy p = policy();
  EXPECT_EQ(check_request(p, with_token()).status, 0);
  RequestFacts none = with_token();
  none.authorization.reset();
  EXPECT_EQ(check_request(p, none).status, 401);
  EXPECT_NE(check_request(p, none).why.find("no token"), std::string::npos);
  RequestFacts query = none;
  query.query_token = p.token;
  const Verdict q = check_request(p, query);
  EXPECT_EQ(q.status, 0);
  EXPECT_TRUE(q.set_cookie);
  RequestFacts cookie = none;
  cookie.cookie = "other=1; " + token_cookie_name(p) + "=" + p.token + "; x=y";
  EXPECT_EQ(check_request(p, cookie).status, 0);
  EXPECT_FALSE(check_request(p, cookie).set_cookie);
  // Another port's cookie is not this station's.
  cookie.cookie = "lungplan_token_9999=" + p.token;
  EXPECT_EQ(check_request(p, cookie).status, 401);
  for (const std::string& wrong : {p.token.substr(1), p.token + "0", std::string(p.token.size(), '0'), std::string()}) {
    RequestFacts w = none;
    w.authorization = "Bearer " + wrong;
    EXPECT_EQ(check_request(p, w).status, 401) << wrong;
  }
  RequestFacts favicon = none;
  favicon.path = "/favicon.ico";
  EXPECT_EQ(check_request(p, favicon).status, 0);
  AccessPolicy open = p;
  open.token.clear();
  EXPECT_EQ(check_request(open, none).status, 0);
}

TEST(ServeAccess, SameTokenComparesEveryByteWhateverTheOthersAre) {
  EXPECT_TRUE(same_token("abcdef", "abcdef"));
  EXPECT_FALSE(same_token("abcdef", "abcdeg"));
  EXPECT_FALSE(same_token("abcdef", "bbcdef"));
  EXPECT_FALSE(same_token("abcdef", "abcde"));
  EXPECT_FALSE(same_token("abcdef", "abcdefg"));
  EXPECT_FALSE(same_token("", ""));  // no token never matches
  // The tokens drawn are 64 hex digits, and two draws differ.
  const std::string a = random_token(), b = random_token();
  EXPECT_EQ(a.size(), 64u);
  EXPECT_EQ(a.find_first_not_of("0123456789abcdef"), std::string::npos);
  EXPECT_NE(a, b);
}

TEST(ServeAccess, AHostThatIsNotTheStationsIsRefusedSoRebindingFails) {
  AccessPolicy p = policy();
  for (const char* host : {"127.0.0.1:8080", "localhost:8080", "LOCALHOST", "[::1]:8080", "127.0.0.1"}) {
    RequestFacts r = with_token();
    r.host = host;
    EXPECT_EQ(check_request(p, r).status, 0) << host;
  }
  for (const char* host : {"evil.example", "evil.example:8080", "127.0.0.1.evil.example", "10.0.0.5:8080", ""}) {
    RequestFacts r = with_token();
    r.host = host;
    EXPECT_EQ(check_request(p, r).status, 403) << host;
  }
  RequestFacts no_host = with_token();
  no_host.host.reset();
  EXPECT_EQ(check_request(p, no_host).status, 403);
  p.allowed_hosts = {"Station.Lab"};
  RequestFacts named = with_token();
  named.host = "station.lab:8080";
  EXPECT_EQ(check_request(p, named).status, 0);
  // Listening everywhere: any address literal (no DNS name, no rebinding), names only when allowed.
  p.bound_host = "0.0.0.0";
  p.allowed_hosts.clear();
  named.host = "192.168.1.7:8080";
  EXPECT_EQ(check_request(p, named).status, 0);
  named.host = "station.lab";
  EXPECT_EQ(check_request(p, named).status, 403);
  EXPECT_EQ(host_name("[::1]:80"), "::1");
  EXPECT_EQ(host_name("Example.COM:443"), "example.com");
  EXPECT_EQ(host_name("fe80::1"), "fe80::1");
}

TEST(ServeAccess, AnotherSitesRequestIsRefusedButALinkMayOpenThePage) {
  const AccessPolicy p = policy();
  for (const char* origin : {"http://evil.example", "http://127.0.0.1:9999", "null", "https://127.0.0.1:8080"}) {
    RequestFacts r = with_token("POST", "/api/save");
    r.origin = origin;
    EXPECT_EQ(check_request(p, r).status, 403) << origin;
  }
  RequestFacts own = with_token("POST", "/api/plan");
  own.origin = "http://127.0.0.1:8080";
  own.sec_fetch_site = "same-origin";
  EXPECT_EQ(check_request(p, own).status, 0);
  for (const char* site : {"cross-site", "same-site"}) {
    RequestFacts r = with_token("GET", "/api/volume/lungs");
    r.sec_fetch_site = site;
    EXPECT_EQ(check_request(p, r).status, 403) << site;
  }
  RequestFacts link = with_token("GET", "/");
  link.sec_fetch_site = "cross-site";
  link.sec_fetch_mode = "navigate";
  EXPECT_EQ(check_request(p, link).status, 0);
  link.path = "/api/workspace";  // a navigation to the API from elsewhere is no link to the page
  EXPECT_EQ(check_request(p, link).status, 403);
}

TEST(ServeAccess, APostMustSayItsBodyIsJson) {
  const AccessPolicy p = policy();
  for (const char* type : {"text/plain", "application/x-www-form-urlencoded", "multipart/form-data; b=x", ""}) {
    RequestFacts r = with_token("POST", "/api/save");
    r.content_type = type;
    EXPECT_EQ(check_request(p, r).status, 415) << type;
  }
  RequestFacts none = with_token("POST", "/api/save");
  none.content_type.reset();
  EXPECT_EQ(check_request(p, none).status, 415);
  RequestFacts charset = with_token("POST", "/api/save");
  charset.content_type = "Application/JSON; charset=utf-8";
  EXPECT_EQ(check_request(p, charset).status, 0);
  RequestFacts options = with_token("OPTIONS", "/api/save");
  EXPECT_EQ(check_request(p, options).status, 405);
}

TEST(ServeAccess, TheCookieIsHttpOnlyStrictAndSecureUnderTls) {
  AccessPolicy p = policy();
  const std::string c = token_cookie(p);
  EXPECT_EQ(c.rfind("lungplan_token_8080=" + p.token + ";", 0), 0u);
  EXPECT_NE(c.find("HttpOnly"), std::string::npos);
  EXPECT_NE(c.find("SameSite=Strict"), std::string::npos);
  EXPECT_EQ(c.find("Secure"), std::string::npos);
  p.tls = true;
  EXPECT_NE(token_cookie(p).find("Secure"), std::string::npos);
}

TEST(ServeAccess, ATokenFileIsReadOrRefusedNamingIt) {
  test::TempDir dir("serve-token");
  const auto good = dir.path() / "good.token", bad = dir.path() / "bad.token", spaced = dir.path() / "sp.token";
  test::write_text(good, "  a-token-of-enough-length  \nsecond line\n");
  test::write_text(bad, "short\n");
  test::write_text(spaced, "a token with spaces in it\n");
  EXPECT_EQ(read_token_file(good.string()), "a-token-of-enough-length");
  for (const auto& f : {bad, spaced, dir.path() / "absent.token"}) {
    try {
      (void)read_token_file(f.string());
      ADD_FAILURE() << f;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ExitCode::usage);
      EXPECT_NE(std::string(e.what()).find(f.filename().string()), std::string::npos) << e.what();
    }
  }
  EXPECT_TRUE(is_loopback("127.0.0.2"));
  EXPECT_TRUE(is_loopback("::1"));
  EXPECT_FALSE(is_loopback("0.0.0.0"));
  EXPECT_FALSE(is_loopback("192.168.0.1"));
}

TEST(ServeRequests, APlanQueryIsParsedOrRefusedNamingTheKey) {
  const PlanQuery q = parse_plan_query(R"({"target": [1, 2.5, -3], "frame": "RAS", "time_limit": 2, "seed": 7,
                                           "first_only": true, "id": "n1", "robot": "thin"})");
  EXPECT_EQ(q.frame, Frame::RAS);
  EXPECT_DOUBLE_EQ(q.target.y(), 2.5);
  EXPECT_EQ(q.seed.value(), 7);
  EXPECT_TRUE(q.first_only.value());
  EXPECT_EQ(q.id, "n1");
  EXPECT_EQ(q.robot, "thin");
  const std::pair<const char*, const char*> bad[] = {{"[1, 2, 3]", "object"},
                                                     {R"({"target": [1, 2]})", "target"},
                                                     {R"({"target": [1, 2, 3], "bogus": 1})", "bogus"},
                                                     {R"({"target": [1, 2, 3], "time_limit": 9999})", "time_limit"},
                                                     {R"({"target": [1, 2, 3], "frame": "XYZ"})", "frame"},
                                                     {"{not json", "JSON"}};
  for (const auto& [body, word] : bad) {
    try {
      (void)parse_plan_query(body);
      ADD_FAILURE() << body;
    } catch (const BadRequest& e) {
      EXPECT_EQ(e.status, 400);
      EXPECT_NE(e.message.find(word), std::string::npos) << body << ": " << e.message;
    }
  }
}
