#include "hdmap/storage/projector_yaml.hpp"

#include <yaml-cpp/eventhandler.h>
#include <yaml-cpp/yaml.h>

#include <charconv>
#include <cmath>
#include <initializer_list>
#include <set>
#include <sstream>
#include <vector>

namespace hdmap::storage {
namespace {

using core::ProjectorInfo;
using core::ProjectorType;

constexpr const char* kContext = "map_projector_info.yaml";

Status Invalid(const std::string& message) { return Status::InvalidArgument(std::string(kContext) + ": " + message); }

std::string Join(std::initializer_list<const char*> items) {
  std::string s;
  for (const char* i : items) s += (s.empty() ? "" : ", ") + std::string(i);
  return s;
}

// Checks that `node` is a mapping whose keys are unique plain scalars from `known`.
Status CheckKeys(const YAML::Node& node, const std::string& prefix, std::initializer_list<const char*> known) {
  std::set<std::string> seen;
  for (const auto& kv : node) {
    if (!kv.first.IsScalar())
      return Invalid("a key of " + (prefix.empty() ? "the top level" : prefix) + " is not a string");
    const std::string key = kv.first.Scalar();
    bool ok = false;
    for (const char* k : known) ok = ok || key == k;
    if (!ok) return Invalid("unknown key '" + prefix + key + "' (known keys: " + Join(known) + ")");
    if (!seen.insert(key).second) return Invalid("duplicate key '" + prefix + key + "'");
  }
  return Status::Ok();
}

Result<std::string> GetString(const YAML::Node& node, const std::string& name) {
  if (!node.IsScalar()) return Invalid("'" + name + "' must be a string");
  return node.Scalar();
}

Result<double> GetNumber(const YAML::Node& node, const std::string& name) {
  if (!node.IsScalar()) return Invalid("'" + name + "' must be a number");
  double v = 0.0;
  if (!YAML::convert<double>::decode(node, v)) {
    return Invalid("'" + name + "' must be a number, got '" + node.Scalar() + "'");
  }
  return v;
}

// Shortest decimal that reads back to the same double ("35.6762", "0.9996", "0.0").
std::string NumberText(double v) {
  if (std::isnan(v)) return ".nan";
  if (std::isinf(v)) return v > 0 ? ".inf" : "-.inf";
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof(buf), v);
  std::string s(buf, res.ptr);
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s;
}

Result<ProjectorInfo> ParseRoot(const YAML::Node& root) {
  if (!root || root.IsNull()) return Invalid("the document is empty; missing required key 'projector_type'");
  if (!root.IsMap()) return Invalid("the top level must be a mapping of keys to values");
  HDMAP_RETURN_IF_ERROR(
      CheckKeys(root, "", {"projector_type", "vertical_datum", "mgrs_grid", "map_origin", "scale_factor"}));

  ProjectorInfo info;
  const YAML::Node type_node = root["projector_type"];
  if (!type_node) return Invalid("missing required key 'projector_type'");
  HDMAP_ASSIGN_OR_RETURN(const std::string type_name, GetString(type_node, "projector_type"));
  auto type = core::ParseProjectorType(type_name);
  if (!type.ok()) return Invalid(type.status().message());
  info.projector_type = *type;
  const std::string type_text(core::ProjectorTypeName(info.projector_type));

  if (const YAML::Node n = root["vertical_datum"]) {
    HDMAP_ASSIGN_OR_RETURN(const std::string datum_name, GetString(n, "vertical_datum"));
    auto datum = core::ParseVerticalDatum(datum_name);
    if (!datum.ok()) return Invalid(datum.status().message());
    info.vertical_datum = *datum;
  }

  const YAML::Node grid = root["mgrs_grid"];
  if (core::UsesMgrsGrid(info.projector_type)) {
    if (!grid) return Invalid("missing required key 'mgrs_grid' (projector_type " + type_text + ")");
    HDMAP_ASSIGN_OR_RETURN(info.mgrs_grid, GetString(grid, "mgrs_grid"));
  } else if (grid) {
    return Invalid("key 'mgrs_grid' is not used by projector_type " + type_text + "; remove it");
  }

  const YAML::Node origin = root["map_origin"];
  if (core::UsesMapOrigin(info.projector_type)) {
    if (!origin) return Invalid("missing required key 'map_origin' (projector_type " + type_text + ")");
    if (!origin.IsMap()) return Invalid("'map_origin' must be a mapping with latitude, longitude and altitude");
    HDMAP_RETURN_IF_ERROR(CheckKeys(origin, "map_origin.", {"latitude", "longitude", "altitude"}));
    const YAML::Node lat = origin["latitude"];
    const YAML::Node lon = origin["longitude"];
    if (!lat) return Invalid("missing required key 'map_origin.latitude'");
    if (!lon) return Invalid("missing required key 'map_origin.longitude'");
    HDMAP_ASSIGN_OR_RETURN(info.map_origin.latitude_deg, GetNumber(lat, "map_origin.latitude"));
    HDMAP_ASSIGN_OR_RETURN(info.map_origin.longitude_deg, GetNumber(lon, "map_origin.longitude"));
    if (const YAML::Node alt = origin["altitude"]) {
      HDMAP_ASSIGN_OR_RETURN(info.map_origin.altitude_m, GetNumber(alt, "map_origin.altitude"));
    }
  } else if (origin) {
    return Invalid("key 'map_origin' is not used by projector_type " + type_text + "; remove it");
  }

  if (const YAML::Node sf = root["scale_factor"]) {
    HDMAP_ASSIGN_OR_RETURN(const double v, GetNumber(sf, "scale_factor"));
    if (core::UsesScaleFactor(info.projector_type)) {
      info.scale_factor = v;
    } else {
      // Autoware overwrites scale_factor for these types; accept only the value it would use
      // (it stores a float32, hence the tolerance), so a file never says something untrue.
      const double forced = core::EffectiveScaleFactor(info);
      if (!(std::abs(v - forced) <= 1e-6)) {
        return Invalid("key 'scale_factor' (" + NumberText(v) + ") is not used by projector_type " + type_text +
                       ", which always uses " + NumberText(forced) + "; remove it");
      }
    }
  }

  const Status valid = core::ValidateProjectorInfo(info);
  if (!valid.ok()) return Invalid(valid.message());
  return info;
}

// The number of YAML documents in `text`, counted up to `limit`. Not YAML::LoadAll: yaml-cpp 0.7
// loops forever on some malformed streams (a leading ',': jbeder/yaml-cpp#1040), allocating one
// document after another without consuming input (found by tests/fuzz projector_yaml_fuzz);
// counting stops at the limit. Throws YAML::Exception on a syntax error.
size_t CountDocuments(const std::string& text, size_t limit) {
  struct Ignore final : YAML::EventHandler {
    void OnDocumentStart(const YAML::Mark&) override {}
    void OnDocumentEnd() override {}
    void OnNull(const YAML::Mark&, YAML::anchor_t) override {}
    void OnAlias(const YAML::Mark&, YAML::anchor_t) override {}
    void OnScalar(const YAML::Mark&, const std::string&, YAML::anchor_t, const std::string&) override {}
    void OnSequenceStart(const YAML::Mark&, const std::string&, YAML::anchor_t, YAML::EmitterStyle::value) override {}
    void OnSequenceEnd() override {}
    void OnMapStart(const YAML::Mark&, const std::string&, YAML::anchor_t, YAML::EmitterStyle::value) override {}
    void OnMapEnd() override {}
  } ignore;
  std::istringstream in(text);
  YAML::Parser parser(in);
  size_t n = 0;
  while (n < limit && parser.HandleNextDocument(ignore)) ++n;
  return n;
}

}  // namespace

Result<ProjectorInfo> ParseProjectorInfoYaml(const std::string& text) {
  YAML::Node root;
  try {
    if (CountDocuments(text, 2) > 1) return Invalid("expected one YAML document, found more");
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    return Invalid("YAML syntax error at line " + std::to_string(e.mark.line + 1) + ", column " +
                   std::to_string(e.mark.column + 1) + ": " + e.msg);
  }
  try {
    return ParseRoot(root);
  } catch (const YAML::Exception& e) {
    return Invalid(std::string("unexpected YAML structure: ") + e.what());
  }
}

std::string ProjectorInfoToYaml(const ProjectorInfo& info) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  out << YAML::Key << "projector_type" << YAML::Value << std::string(core::ProjectorTypeName(info.projector_type));
  out << YAML::Key << "vertical_datum" << YAML::Value << std::string(core::VerticalDatumName(info.vertical_datum));
  if (core::UsesMgrsGrid(info.projector_type)) out << YAML::Key << "mgrs_grid" << YAML::Value << info.mgrs_grid;
  if (core::UsesMapOrigin(info.projector_type)) {
    out << YAML::Key << "map_origin" << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "latitude" << YAML::Value << NumberText(info.map_origin.latitude_deg) << YAML::Comment("[deg]");
    out << YAML::Key << "longitude" << YAML::Value << NumberText(info.map_origin.longitude_deg)
        << YAML::Comment("[deg]");
    out << YAML::Key << "altitude" << YAML::Value << NumberText(info.map_origin.altitude_m) << YAML::Comment("[m]");
    out << YAML::EndMap;
  }
  if (core::UsesScaleFactor(info.projector_type)) {
    out << YAML::Key << "scale_factor" << YAML::Value << NumberText(info.scale_factor);
  }
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

}  // namespace hdmap::storage
