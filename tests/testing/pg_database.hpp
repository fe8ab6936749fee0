// hdmap::testing::PgDatabase: a fresh PostgreSQL database for one test, dropped on destruction,
// on the throw-away server `tools/pg-test.sh start` runs (ctest starts it as the fixture
// "postgres" and passes its directory to the tests at build time: HDMAP_TEST_PG_DIR/url).
// Not finding the server is an error, never a skip: run the tests through ctest, or start it by
// hand with `tools/pg-test.sh start <that dir>`.
#pragma once

#include <libpq-fe.h>

#include <cstdlib>
#include <fstream>
#include <random>
#include <stdexcept>
#include <string>

namespace hdmap::testing {

class PgDatabase {
 public:
  PgDatabase() {
    const std::string server = ServerUrl();
    std::random_device rd;
    name_ = "t_" + std::to_string(rd()) + "_" + std::to_string(rd());
    Admin(server, "CREATE DATABASE " + name_);
    const size_t slash = server.rfind('/');
    url_ = server.substr(0, slash + 1) + name_;
    admin_url_ = server;
  }
  ~PgDatabase() {
    try {
      Admin(admin_url_, "DROP DATABASE IF EXISTS " + name_ + " WITH (FORCE)");
    } catch (const std::exception&) {
      // the server is gone: nothing to drop
    }
  }
  PgDatabase(const PgDatabase&) = delete;
  PgDatabase& operator=(const PgDatabase&) = delete;

  /// URI of this test's database.
  const std::string& url() const { return url_; }

  /// URI of the server's "hdmap" database (tools/pg-test.sh writes it).
  static std::string ServerUrl() {
    const std::string file = std::string(HDMAP_TEST_PG_DIR) + "/url";
    std::ifstream f(file);
    std::string url;
    if (!(f >> url) || url.empty()) {
      throw std::runtime_error("no PostgreSQL test server (" + file +
                               " missing): run through ctest, or tools/pg-test.sh start " HDMAP_TEST_PG_DIR);
    }
    return url;
  }

  /// The integer in the first row and column of `sql`'s result on `url`.
  static long long QueryInt(const std::string& url, const std::string& sql) {
    long long v = 0;
    Run(url, sql, &v);
    return v;
  }

  /// Runs one statement on `url` (outside a transaction). Throws with the server's message.
  static void Admin(const std::string& url, const std::string& sql) { Run(url, sql, nullptr); }

 private:
  static void Run(const std::string& url, const std::string& sql, long long* first) {
    PGconn* c = PQconnectdb(url.c_str());
    if (PQstatus(c) != CONNECTION_OK) {
      const std::string msg = PQerrorMessage(c);
      PQfinish(c);
      throw std::runtime_error("cannot connect to the PostgreSQL test server: " + msg);
    }
    PGresult* r = PQexec(c, sql.c_str());
    const bool ok = PQresultStatus(r) == PGRES_COMMAND_OK || PQresultStatus(r) == PGRES_TUPLES_OK;
    if (ok && first != nullptr && PQntuples(r) > 0) *first = std::atoll(PQgetvalue(r, 0, 0));
    const std::string msg = PQresultErrorMessage(r);
    PQclear(r);
    PQfinish(c);
    if (!ok) throw std::runtime_error(sql + ": " + msg);
  }

  std::string name_, url_, admin_url_;
};

}  // namespace hdmap::testing
