// map_projector_yaml_test: map_projector_info.yaml parsing (Autoware's documented files), strictness,
// exact round trips, and the file helpers on real files in a temp dir.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/tools/map_projector_yaml.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::tools {
namespace {

using core::ProjectorInfo;
using core::ProjectorType;
using core::VerticalDatum;

// The examples of autoware_map_projection_loader's README (autoware_core, map/autoware_map_projection_loader),
// including its comments, and the older form with map_origin.altitude.
constexpr const char* kAutowareMgrs = R"(# map_projector_info.yaml
projector_type: MGRS
vertical_datum: WGS84
mgrs_grid: 54SUE
)";
constexpr const char* kAutowareLocalCartesianUtm = R"(# map_projector_info.yaml
projector_type: LocalCartesianUTM
vertical_datum: WGS84
map_origin:
  latitude: 35.6762 # [deg]
  longitude: 139.6503 # [deg]
  altitude: 0.0 # [m]
)";
constexpr const char* kAutowareLocalCartesian = R"(# map_projector_info.yaml
projector_type: LocalCartesian
vertical_datum: WGS84
map_origin:
  latitude: 35.6762 # [deg]
  longitude: 139.6503 # [deg]
)";
constexpr const char* kAutowareTransverseMercator = R"(# map_projector_info.yaml
projector_type: TransverseMercator
vertical_datum: WGS84
map_origin:
  latitude: 35.6762 # [deg]
  longitude: 139.6503 # [deg]
scale_factor: 0.9996
)";
constexpr const char* kAutowareLocal = "# map_projector_info.yaml\nprojector_type: Local\n";

ProjectorInfo MustParse(const std::string& text) {
  auto r = ParseProjectorInfoYaml(text);
  EXPECT_TRUE(r.ok()) << r.status().ToString() << "\n" << text;
  return r.ok() ? *r : ProjectorInfo{};
}

void ExpectError(const Status& s, StatusCode code, const std::string& needle) {
  EXPECT_EQ(s.code(), code) << s.ToString();
  EXPECT_NE(s.message().find(needle), std::string::npos) << "'" << needle << "' not in: " << s.message();
}

void ExpectRejected(const std::string& text, const std::string& needle) {
  ExpectError(ParseProjectorInfoYaml(text).status(), StatusCode::kInvalidArgument, needle);
}

void ExpectRoundTrip(const ProjectorInfo& info) {
  const std::string yaml = ProjectorInfoToYaml(info);
  auto back = ParseProjectorInfoYaml(yaml);
  ASSERT_TRUE(back.ok()) << back.status().ToString() << "\n" << yaml;
  EXPECT_EQ(*back, info) << yaml;
}

TEST(ProjectorInfoYaml, ParsesAutowareReadmeFiles) {
  const ProjectorInfo mgrs = MustParse(kAutowareMgrs);
  EXPECT_EQ(mgrs.projector_type, ProjectorType::kMgrs);
  EXPECT_EQ(mgrs.vertical_datum, VerticalDatum::kWgs84);
  EXPECT_EQ(mgrs.mgrs_grid, "54SUE");

  const ProjectorInfo utm = MustParse(kAutowareLocalCartesianUtm);
  EXPECT_EQ(utm.projector_type, ProjectorType::kLocalCartesianUtm);
  EXPECT_EQ(utm.map_origin.latitude_deg, 35.6762);
  EXPECT_EQ(utm.map_origin.longitude_deg, 139.6503);
  EXPECT_EQ(utm.map_origin.altitude_m, 0.0);

  const ProjectorInfo lc = MustParse(kAutowareLocalCartesian);
  EXPECT_EQ(lc.projector_type, ProjectorType::kLocalCartesian);
  EXPECT_EQ(lc.map_origin.altitude_m, 0.0);  // absent: default 0, as Autoware's loader

  const ProjectorInfo tm = MustParse(kAutowareTransverseMercator);
  EXPECT_EQ(tm.projector_type, ProjectorType::kTransverseMercator);
  EXPECT_EQ(tm.scale_factor, 0.9996);

  EXPECT_EQ(MustParse(kAutowareLocal).projector_type, ProjectorType::kLocal);
  // TransverseMercator without scale_factor: Autoware's default 0.9996.
  const ProjectorInfo tm_default =
      MustParse("projector_type: TransverseMercator\nmap_origin: {latitude: 35.0, longitude: 135.0, altitude: 12.5}\n");
  EXPECT_EQ(tm_default.scale_factor, 0.9996);
  EXPECT_EQ(tm_default.vertical_datum, VerticalDatum::kWgs84);  // absent: WGS84
  EXPECT_EQ(tm_default.map_origin.altitude_m, 12.5);
}

TEST(ProjectorInfoYaml, ParsedFilesBuildWorkingProjectors) {
  for (const char* text :
       {kAutowareMgrs, kAutowareLocalCartesianUtm, kAutowareLocalCartesian, kAutowareTransverseMercator}) {
    auto proj = core::MapProjector::Create(MustParse(text));
    ASSERT_TRUE(proj.ok()) << proj.status().ToString();
    auto v = proj->Forward(35.6762, 139.6503, 0.0);
    ASSERT_TRUE(v.ok()) << v.status().ToString();
    if (proj->info().projector_type != ProjectorType::kMgrs) {
      EXPECT_LT(v->norm(), 1e-9) << proj->Describe();
    }
  }
}

TEST(ProjectorInfoYaml, RoundTripsTheReadmeFilesAndRandomOrigins) {
  for (const char* text : {kAutowareMgrs, kAutowareLocalCartesianUtm, kAutowareLocalCartesian,
                           kAutowareTransverseMercator, kAutowareLocal}) {
    ExpectRoundTrip(MustParse(text));
  }
  std::mt19937_64 rng(20261212);
  std::uniform_real_distribution<double> lat(-79.9, 83.9), lon(-180.0, 180.0), alt(-500.0, 5000.0), k(0.5, 1.5);
  const ProjectorType types[] = {ProjectorType::kLocalCartesian, ProjectorType::kLocalCartesianUtm,
                                 ProjectorType::kTransverseMercator};
  for (int i = 0; i < 300; ++i) {
    ProjectorInfo info;
    info.projector_type = types[i % 3];
    info.vertical_datum = i % 2 ? VerticalDatum::kEgm2008 : VerticalDatum::kWgs84;
    info.map_origin = {lat(rng), lon(rng), i % 5 ? alt(rng) : 0.0};
    if (info.projector_type == ProjectorType::kTransverseMercator) info.scale_factor = k(rng);
    ExpectRoundTrip(info);
  }
  ProjectorInfo grid;
  grid.projector_type = ProjectorType::kMgrs;
  grid.mgrs_grid = "31CEM";
  grid.vertical_datum = VerticalDatum::kEgm2008;
  ExpectRoundTrip(grid);
}

TEST(ProjectorInfoYaml, WriterOutputLooksLikeAutowaresFile) {
  const std::string yaml = ProjectorInfoToYaml(MustParse(kAutowareLocalCartesianUtm));
  EXPECT_NE(yaml.find("projector_type: LocalCartesianUTM\n"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("vertical_datum: WGS84\n"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("  latitude: 35.6762"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("  altitude: 0.0"), std::string::npos) << yaml;
  EXPECT_EQ(yaml.find("scale_factor"), std::string::npos) << yaml;  // only TransverseMercator has one
  EXPECT_EQ(yaml.find("mgrs_grid"), std::string::npos) << yaml;
}

TEST(ProjectorInfoYaml, RejectsUnknownAndDuplicateKeys) {
  ExpectRejected(std::string(kAutowareMgrs) + "projector_typo: MGRS\n", "unknown key 'projector_typo'");
  ExpectRejected(
      "projector_type: LocalCartesianUTM\nmap_origin:\n  latitude: 35.0\n  longitude: 139.0\n  elevation: 3.0\n",
      "unknown key 'map_origin.elevation'");
  ExpectRejected("projector_type: MGRS\nmgrs_grid: 54SUE\nmgrs_grid: 53SPU\n", "duplicate key 'mgrs_grid'");
  ExpectRejected("projector_type: LocalCartesian\nmap_origin: {latitude: 1, latitude: 2, longitude: 3}\n",
                 "duplicate key 'map_origin.latitude'");
}

TEST(ProjectorInfoYaml, RejectsMissingRequiredKeys) {
  ExpectRejected("vertical_datum: WGS84\n", "missing required key 'projector_type'");
  ExpectRejected("", "missing required key 'projector_type'");
  ExpectRejected("projector_type: MGRS\nvertical_datum: WGS84\n", "missing required key 'mgrs_grid'");
  ExpectRejected("projector_type: LocalCartesianUTM\n", "missing required key 'map_origin'");
  ExpectRejected("projector_type: TransverseMercator\nmap_origin:\n  longitude: 139.0\n",
                 "missing required key 'map_origin.latitude'");
  ExpectRejected("projector_type: LocalCartesian\nmap_origin:\n  latitude: 35.0\n",
                 "missing required key 'map_origin.longitude'");
}

TEST(ProjectorInfoYaml, RejectsKeysTheTypeDoesNotUse) {
  ExpectRejected("projector_type: LocalCartesianUTM\nmgrs_grid: 54SUE\nmap_origin: {latitude: 35, longitude: 139}\n",
                 "'mgrs_grid' is not used by projector_type LocalCartesianUTM");
  ExpectRejected("projector_type: MGRS\nmgrs_grid: 54SUE\nmap_origin: {latitude: 35, longitude: 139}\n",
                 "'map_origin' is not used by projector_type MGRS");
  ExpectRejected("projector_type: Local\nmap_origin: {latitude: 35, longitude: 139}\n", "'map_origin' is not used");
  // scale_factor: only the value Autoware forces is tolerated for the types that ignore it.
  EXPECT_EQ(MustParse(std::string(kAutowareMgrs) + "scale_factor: 0.9996\n").mgrs_grid, "54SUE");
  EXPECT_EQ(MustParse(std::string(kAutowareLocalCartesian) + "scale_factor: 1.0\n").projector_type,
            ProjectorType::kLocalCartesian);
  ExpectRejected(std::string(kAutowareMgrs) + "scale_factor: 1.0\n", "which always uses 0.9996");
  ExpectRejected(std::string(kAutowareLocalCartesianUtm) + "scale_factor: 0.5\n", "'scale_factor'");
}

TEST(ProjectorInfoYaml, RejectsBadValuesNamingTheKey) {
  ExpectRejected("projector_type: UTM\n", "projector_type 'UTM' is not one of");
  ExpectRejected("projector_type: [MGRS]\n", "'projector_type' must be a string");
  ExpectRejected("projector_type: MGRS\nmgrs_grid: 54SUE\nvertical_datum: EGM96\n", "vertical_datum 'EGM96'");
  ExpectRejected("projector_type: MGRS\nmgrs_grid: 54SZZ\n", "mgrs_grid '54SZZ'");
  ExpectRejected("projector_type: MGRS\nmgrs_grid: 54SUE12\n", "must name a 100 km square");
  ExpectRejected("projector_type: LocalCartesian\nmap_origin: {latitude: north, longitude: 139}\n",
                 "'map_origin.latitude' must be a number, got 'north'");
  ExpectRejected("projector_type: LocalCartesian\nmap_origin: {latitude: 35, longitude: [1, 2]}\n",
                 "'map_origin.longitude' must be a number");
  ExpectRejected("projector_type: LocalCartesian\nmap_origin: 35.0\n", "'map_origin' must be a mapping");
  ExpectRejected("projector_type: LocalCartesianUTM\nmap_origin: {latitude: 95.5, longitude: 139}\n",
                 "map_origin.latitude 95.5 is outside [-90, 90]");
  ExpectRejected("projector_type: LocalCartesianUTM\nmap_origin: {latitude: .nan, longitude: 139}\n",
                 "map_origin.latitude is not finite");
  ExpectRejected("projector_type: LocalCartesian\nmap_origin: {latitude: 35, longitude: 139, altitude: 1e999}\n",
                 "'map_origin.altitude' must be a number");
  ExpectRejected("projector_type: TransverseMercator\nmap_origin: {latitude: 35, longitude: 139}\nscale_factor: 0\n",
                 "scale_factor 0 must be finite and > 0");
}

TEST(ProjectorInfoYaml, RejectsMalformedYaml) {
  ExpectRejected("projector_type: MGRS\nmap_origin: {latitude: 35, longitude: [1, 2}\n", "YAML syntax error at line");
  ExpectRejected("- projector_type\n- MGRS\n", "the top level must be a mapping");
  ExpectRejected("projector_type: MGRS\nmgrs_grid: 54SUE\n---\nprojector_type: Local\n", "one YAML document, found more");
  // yaml-cpp 0.7's LoadAll loops forever, allocating, on a leading comma (jbeder/yaml-cpp#1040;
  // found by tests/fuzz projector_yaml_fuzz): the parser must answer, not hang.
  ExpectRejected(",e:", "");
  ExpectRejected(",", "");
  ExpectRejected("projector_type: MGRS\n,", "");
  ExpectRejected("? [a, b]\n: 1\nprojector_type: Local\n", "is not a string");
}

TEST(ProjectorInfoYaml, HostileInputGivesCleanErrors) {
  // Every truncation and every single-byte substitution of a real file: either a valid result or
  // INVALID_ARGUMENT, never a crash or another code (the asan preset runs this too).
  const std::string base = kAutowareLocalCartesianUtm;
  int ok = 0, rejected = 0;
  auto check = [&](const std::string& text) {
    auto r = ParseProjectorInfoYaml(text);
    if (r.ok()) {
      ++ok;
      EXPECT_TRUE(core::ValidateProjectorInfo(*r).ok());
    } else {
      ++rejected;
      EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << r.status().ToString();
    }
  };
  for (size_t n = 0; n < base.size(); ++n) check(base.substr(0, n));
  for (size_t i = 0; i < base.size(); ++i) {
    for (const char c : {'\0', ':', '[', '{', '-', '\n', '"', '&', '*', '!', 'x', '9', '\xff'}) {
      std::string t = base;
      t[i] = c;
      check(t);
    }
  }
  EXPECT_GT(ok, 0);
  EXPECT_GT(rejected, 0);
  // Deep nesting (yaml-cpp's depth guard) and a huge flat mapping.
  ExpectRejected("projector_type: " + std::string(30000, '['), "YAML syntax error");
  std::string wide = "projector_type: Local\n";
  for (int i = 0; i < 5000; ++i) {
    wide += 'k';
    wide += std::to_string(i);
    wide += ": 1\n";
  }
  ExpectRejected(wide, "unknown key 'k0'");
}

TEST(ProjectorInfoYaml, EgmMapParsesButNeedsAGeoidToProject) {
  const ProjectorInfo info = MustParse("projector_type: MGRS\nvertical_datum: EGM2008\nmgrs_grid: 54SUE\n");
  EXPECT_EQ(info.vertical_datum, VerticalDatum::kEgm2008);
  ExpectError(core::MapProjector::Create(info).status(), StatusCode::kFailedPrecondition,
              "EGM2008 needs a geoid model");
}

TEST(ProjectorInfoFile, WritesAndReadsAMapDirectory) {
  testing::TempDir dir;
  const ProjectorInfo info = MustParse(kAutowareTransverseMercator);
  const std::string path = (std::filesystem::path(dir.path()) / kProjectorInfoFileName).string();
  ASSERT_TRUE(WriteProjectorInfoFile(path, info).ok());
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  auto back = ReadProjectorInfoFromMapDir(dir.path());
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(*back, info);
  auto direct = ReadProjectorInfoFile(path);
  ASSERT_TRUE(direct.ok());
  EXPECT_EQ(*direct, info);
}

TEST(ProjectorInfoFile, ReportsMissingOversizedAndInvalidFiles) {
  testing::TempDir dir;
  const std::filesystem::path root(dir.path());
  ExpectError(ReadProjectorInfoFromMapDir(dir.path()).status(), StatusCode::kNotFound, kProjectorInfoFileName);
  ExpectError(ReadProjectorInfoFile(dir.path()).status(), StatusCode::kInvalidArgument, "not a regular file");

  const std::string big = (root / "big.yaml").string();
  {
    std::ofstream out(big);
    out << kAutowareMgrs;
    for (int i = 0; i < 3000; ++i) out << "# padding line number " << i << " of a file that is too large\n";
  }
  ExpectError(ReadProjectorInfoFile(big).status(), StatusCode::kInvalidArgument, "limit");

  const std::string bad = (root / "bad.yaml").string();
  {
    std::ofstream out(bad);
    out << "projector_type: MGRS\nmgrs_grid: 54SUE\ncolour: blue\n";
  }
  const Status s = ReadProjectorInfoFile(bad).status();
  ExpectError(s, StatusCode::kInvalidArgument, "unknown key 'colour'");
  ExpectError(s, StatusCode::kInvalidArgument, bad);  // the message says which file

  ProjectorInfo invalid;
  invalid.projector_type = ProjectorType::kMgrs;
  invalid.mgrs_grid = "nonsense";
  const std::string out_path = (root / "out.yaml").string();
  ExpectError(WriteProjectorInfoFile(out_path, invalid), StatusCode::kInvalidArgument, "mgrs_grid");
  EXPECT_FALSE(std::filesystem::exists(out_path));
  ExpectError(WriteProjectorInfoFile((root / "no_such_dir" / "x.yaml").string(), MustParse(kAutowareMgrs)),
              StatusCode::kUnavailable, "cannot open");
}

}  // namespace
}  // namespace hdmap::tools
