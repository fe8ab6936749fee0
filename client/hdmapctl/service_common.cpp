#include "service_common.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

namespace hdmap::cli {
namespace {

Result<std::string> ReadText(const std::string& path, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(what + ": cannot read '" + path + "'");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// argv value of --config (either "--config X" or "--config=X"), or "".
std::string ConfigFlag(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--config" && i + 1 < argc) return argv[i + 1];
    if (a.rfind("--config=", 0) == 0) return a.substr(9);
  }
  return {};
}

Status LoadFile(const std::string& path, GlobalOptions* g) {
  HDMAP_ASSIGN_OR_RETURN(std::string text, ReadText(path, "config file"));
  try {
    const YAML::Node root = YAML::Load(text);
    if (root.IsNull()) return Status::Ok();
    if (!root.IsMap()) return Status::InvalidArgument(path + ": expected a mapping");
    std::set<std::string> seen;
    for (const auto& kv : root) {
      const std::string k = kv.first.Scalar();
      if (!seen.insert(k).second) return Status::InvalidArgument(path + ": " + k + ": duplicate key");
      if (!kv.second.IsScalar()) return Status::InvalidArgument(path + ": " + k + ": expected a string");
      const std::string v = kv.second.Scalar();
      if (k == "server") {
        g->server = v;
      } else if (k == "token") {
        g->token = v;
      } else if (k == "ca_cert") {
        const std::filesystem::path p(v);
        g->ca_cert = p.is_absolute() ? v : (std::filesystem::path(path).parent_path() / p).string();
      } else if (k == "tls_server_name") {
        g->tls_server_name = v;
      } else {
        return Status::InvalidArgument(path + ": " + k +
                                       ": unknown key (known: server, token, ca_cert, tls_server_name)");
      }
    }
  } catch (const YAML::Exception& e) {
    return Status::InvalidArgument(path + ": " + e.what());
  }
  return Status::Ok();
}

bool ParseDoubles(const std::string& s, double out[4]) {
  std::stringstream ss(s);
  std::string item;
  int n = 0;
  while (std::getline(ss, item, ',')) {
    if (n >= 4) return false;
    char* end = nullptr;
    out[n] = std::strtod(item.c_str(), &end);
    if (end == item.c_str() || *end != '\0') return false;
    ++n;
  }
  return n == 4;
}

}  // namespace

bool LoadConfigAndEnv(int argc, char** argv, GlobalOptions* g) {
  std::string path = ConfigFlag(argc, argv);
  bool named = !path.empty();
  if (path.empty()) {
    if (const char* env = std::getenv("HDMAP_CONFIG")) {
      path = env;
      named = true;
    }
  }
  if (path.empty()) {
    if (const char* home = std::getenv("HOME")) {
      const std::string def = std::string(home) + "/.config/hdmap/hdmapctl.yaml";
      if (std::filesystem::exists(def)) path = def;
    }
  }
  if (!path.empty()) {
    Status s = LoadFile(path, g);
    if (!s.ok() && (named || s.code() != StatusCode::kNotFound)) {
      std::fprintf(stderr, "hdmapctl: %s\n", s.ToString().c_str());
      return false;
    }
  }
  if (const char* env = std::getenv("HDMAP_SERVER")) g->server = env;
  if (const char* env = std::getenv("HDMAP_TOKEN")) g->token = env;
  if (const char* env = std::getenv("HDMAP_CA_CERT")) g->ca_cert = env;
  return true;
}

Result<std::unique_ptr<client::MapClient>> ConnectService(const GlobalOptions& g) {
  client::ClientConfig cc;
  cc.token = g.token;
  cc.deadline_ms = static_cast<int>(std::max(1.0, g.timeout_s * 1000.0));
  if (!g.ca_cert.empty()) {
    cc.tls = true;
    HDMAP_ASSIGN_OR_RETURN(cc.ca_cert_pem, ReadText(g.ca_cert, "--ca-cert"));
  }
  cc.tls_server_name = g.tls_server_name;
  return client::MapClient::Connect(g.server, cc);
}

Result<hdmap::v1::Region> ParseRegion(const std::string& bbox, const std::string& latlon) {
  hdmap::v1::Region r;
  if (!bbox.empty() && !latlon.empty()) return Status::InvalidArgument("give --bbox or --latlon, not both");
  double v[4];
  if (!bbox.empty()) {
    if (!ParseDoubles(bbox, v)) return Status::InvalidArgument("--bbox: expected min_x,min_y,max_x,max_y (m)");
    auto* b = r.mutable_map_box();
    b->set_min_x(v[0]);
    b->set_min_y(v[1]);
    b->set_max_x(v[2]);
    b->set_max_y(v[3]);
  } else if (!latlon.empty()) {
    if (!ParseDoubles(latlon, v)) {
      return Status::InvalidArgument("--latlon: expected min_lat,min_lon,max_lat,max_lon (deg)");
    }
    auto* b = r.mutable_lat_lon_box();
    b->set_min_lat_deg(v[0]);
    b->set_min_lon_deg(v[1]);
    b->set_max_lat_deg(v[2]);
    b->set_max_lon_deg(v[3]);
  }
  return r;
}

namespace {

using google::protobuf::FieldDescriptor;

nlohmann::json FieldValue(const google::protobuf::Message& m, const FieldDescriptor* f, int i) {
  const auto* r = m.GetReflection();
  const bool rep = f->is_repeated();
  switch (f->cpp_type()) {
    case FieldDescriptor::CPPTYPE_INT32:
      return rep ? r->GetRepeatedInt32(m, f, i) : r->GetInt32(m, f);
    case FieldDescriptor::CPPTYPE_INT64:
      return rep ? r->GetRepeatedInt64(m, f, i) : r->GetInt64(m, f);
    case FieldDescriptor::CPPTYPE_UINT32:
      return rep ? r->GetRepeatedUInt32(m, f, i) : r->GetUInt32(m, f);
    case FieldDescriptor::CPPTYPE_UINT64:
      return rep ? r->GetRepeatedUInt64(m, f, i) : r->GetUInt64(m, f);
    case FieldDescriptor::CPPTYPE_DOUBLE:
      return rep ? r->GetRepeatedDouble(m, f, i) : r->GetDouble(m, f);
    case FieldDescriptor::CPPTYPE_FLOAT:
      return rep ? r->GetRepeatedFloat(m, f, i) : r->GetFloat(m, f);
    case FieldDescriptor::CPPTYPE_BOOL:
      return rep ? r->GetRepeatedBool(m, f, i) : r->GetBool(m, f);
    case FieldDescriptor::CPPTYPE_ENUM:
      return (rep ? r->GetRepeatedEnum(m, f, i) : r->GetEnum(m, f))->name();
    case FieldDescriptor::CPPTYPE_STRING:
      return rep ? r->GetRepeatedString(m, f, i) : r->GetString(m, f);
    case FieldDescriptor::CPPTYPE_MESSAGE:
      return ProtoToJson(rep ? r->GetRepeatedMessage(m, f, i) : r->GetMessage(m, f));
  }
  return nullptr;
}

}  // namespace

nlohmann::json ProtoToJson(const google::protobuf::Message& m) {
  nlohmann::json j = nlohmann::json::object();
  const auto* d = m.GetDescriptor();
  const auto* r = m.GetReflection();
  for (int k = 0; k < d->field_count(); ++k) {
    const FieldDescriptor* f = d->field(k);
    if (f->type() == FieldDescriptor::TYPE_BYTES) {
      if (!f->is_repeated()) j[f->name() + "_bytes"] = r->GetString(m, f).size();
      continue;
    }
    if (f->is_repeated()) {
      nlohmann::json a = nlohmann::json::array();
      for (int i = 0; i < r->FieldSize(m, f); ++i) a.push_back(FieldValue(m, f, i));
      j[f->name()] = a;
    } else if (f->cpp_type() == FieldDescriptor::CPPTYPE_MESSAGE && !r->HasField(m, f)) {
      if (f->containing_oneof() == nullptr) j[f->name()] = nullptr;
    } else if (f->containing_oneof() != nullptr && !r->HasField(m, f)) {
      continue;
    } else {
      j[f->name()] = FieldValue(m, f, 0);
    }
  }
  return j;
}

Result<int> ParseEnumFlag(const std::string& value, const std::string& flag, const google::protobuf::EnumDescriptor* e,
                          const std::string& prefix) {
  if (value.empty()) return 0;
  std::string name = prefix;
  for (char c : value) name.push_back(static_cast<char>(std::toupper(static_cast<unsigned char>(c))));
  const auto* v = e->FindValueByName(name);
  if (!v || v->number() == 0) {
    std::string known;
    for (int i = 1; i < e->value_count(); ++i) {
      std::string n = e->value(i)->name().substr(prefix.size());
      for (char& c : n) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
      known += (known.empty() ? "" : ", ") + n;
    }
    return Status::InvalidArgument(flag + ": '" + value + "' is not one of " + known);
  }
  return v->number();
}

}  // namespace hdmap::cli
