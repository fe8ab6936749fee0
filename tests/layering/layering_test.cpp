// layering_test: every module's #include lines against the table in docs/architecture.md.
// Debian installs gRPC, protobuf, PCL and spdlog headers in /usr/include, so target dependencies
// alone cannot stop core/ from including them; this test can.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

namespace fs = std::filesystem;

namespace {

struct Rule {
  std::string dir;                     // module directory relative to the repository root
  std::vector<std::string> forbidden;  // include prefixes the module must not use
};

std::string Trim(std::string s) {
  const auto b = s.find_first_not_of(" \t`");
  const auto e = s.find_last_not_of(" \t`");
  return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}

// Parses the table that follows the marker line "<!-- layering-table -->".
std::vector<Rule> ParseRules(const std::string& markdown) {
  std::istringstream in(markdown);
  std::string line;
  bool in_table = false;
  std::vector<Rule> rules;
  while (std::getline(in, line)) {
    if (line.find("<!-- layering-table -->") != std::string::npos) {
      in_table = true;
      continue;
    }
    if (!in_table) continue;
    if (line.rfind("|", 0) != 0) {
      if (!rules.empty()) break;
      continue;
    }
    std::vector<std::string> cells;
    std::stringstream ls(line.substr(1));
    std::string cell;
    while (std::getline(ls, cell, '|')) cells.push_back(Trim(cell));
    if (cells.size() < 2 || cells[0] == "module" || cells[0].rfind("---", 0) == 0) continue;
    Rule r{cells[0], {}};
    std::stringstream fl(cells[1]);
    std::string item;
    while (std::getline(fl, item, ',')) {
      item = Trim(item);
      if (!item.empty()) r.forbidden.push_back(item);
    }
    rules.push_back(r);
  }
  return rules;
}

bool IsForbidden(const Rule& rule, const std::string& header) {
  for (const auto& f : rule.forbidden) {
    if (header.rfind(f, 0) == 0) return true;
  }
  return false;
}

// The header named by an #include line ("" if the line is not one).
std::string IncludedHeader(const std::string& line) {
  size_t i = line.find_first_not_of(" \t");
  if (i == std::string::npos || line[i] != '#') return {};
  i = line.find_first_not_of(" \t", i + 1);
  if (i == std::string::npos || line.compare(i, 7, "include") != 0) return {};
  i = line.find_first_of("<\"", i + 7);
  if (i == std::string::npos) return {};
  const char close = line[i] == '<' ? '>' : '"';
  const size_t j = line.find(close, i + 1);
  return j == std::string::npos ? std::string() : line.substr(i + 1, j - i - 1);
}

std::vector<std::string> Includes(const fs::path& file) {
  std::ifstream in(file);
  std::vector<std::string> out;
  std::string line;
  while (std::getline(in, line)) {
    std::string h = IncludedHeader(line);
    if (!h.empty()) out.push_back(h);
  }
  return out;
}

std::string ReadFile(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace

TEST(Layering, TableParsesAndCatchesAViolation) {
  const auto rules = ParseRules(ReadFile(fs::path(HDMAP_SOURCE_DIR) / "docs" / "architecture.md"));
  ASSERT_GE(rules.size(), 4u) << "the layering table in docs/architecture.md was not found";
  const Rule* core = nullptr;
  for (const auto& r : rules)
    if (r.dir == "core") core = &r;
  ASSERT_NE(core, nullptr);
  // The checker itself must flag the includes the architecture forbids in core.
  EXPECT_TRUE(IsForbidden(*core, "pcl/point_types.h"));
  EXPECT_TRUE(IsForbidden(*core, "grpcpp/grpcpp.h"));
  EXPECT_TRUE(IsForbidden(*core, "google/protobuf/message.h"));
  EXPECT_FALSE(IsForbidden(*core, "Eigen/Dense"));
  EXPECT_FALSE(IsForbidden(*core, "openvdb/openvdb.h"));
  EXPECT_EQ(IncludedHeader("  #  include <pcl/io/pcd_io.h>  // io"), "pcl/io/pcd_io.h");
  EXPECT_EQ(IncludedHeader("#include \"hdmap/core/status.hpp\""), "hdmap/core/status.hpp");
  EXPECT_EQ(IncludedHeader("// #include <pcl/x.h> is a comment"), "");
}

TEST(Layering, NoModuleIncludesAForbiddenHeader) {
  const fs::path root(HDMAP_SOURCE_DIR);
  const auto rules = ParseRules(ReadFile(root / "docs" / "architecture.md"));
  ASSERT_FALSE(rules.empty());
  size_t files = 0;
  std::vector<std::string> violations;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (!entry.is_regular_file()) continue;
    const auto ext = entry.path().extension().string();
    if (ext != ".hpp" && ext != ".cpp" && ext != ".h" && ext != ".cc") continue;
    const std::string rel = fs::relative(entry.path(), root).generic_string();
    if (rel.rfind("build", 0) == 0) continue;
    // The longest matching module directory owns the file (storage/codec before storage).
    const Rule* owner = nullptr;
    for (const auto& r : rules) {
      if (rel.rfind(r.dir + "/", 0) == 0 && (!owner || r.dir.size() > owner->dir.size())) owner = &r;
    }
    if (!owner) continue;
    ++files;
    for (const auto& inc : Includes(entry.path())) {
      if (IsForbidden(*owner, inc)) violations.push_back(rel + " includes <" + inc + "> (module " + owner->dir + ")");
    }
  }
  EXPECT_GT(files, 5u);
  for (const auto& v : violations) ADD_FAILURE() << v;
}
