#include "hdmap/server/config.hpp"

#include <yaml-cpp/yaml.h>

#include "hdmap/workers/pipeline_settings.hpp"

#include <algorithm>
#include <charconv>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>

namespace hdmap::server {
namespace {

namespace fs = std::filesystem;

Status KeyError(const std::string& key, const std::string& what) { return Status::InvalidArgument(key + ": " + what); }

std::string Scalar(const YAML::Node& n) { return n.IsScalar() ? n.Scalar() : std::string(); }

template <typename T>
Status ReadInt(const YAML::Node& n, const std::string& key, T lo, T hi, T* out) {
  if (!n.IsScalar()) return KeyError(key, "expected an integer");
  const std::string s = n.Scalar();
  T v{};
  const auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size() || s.empty()) {
    return KeyError(key, "'" + s + "' is not an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  }
  if (v < lo || v > hi) {
    return KeyError(key, s + " is out of range [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  }
  *out = v;
  return Status::Ok();
}

Status ReadBool(const YAML::Node& n, const std::string& key, bool* out) {
  const std::string s = Scalar(n);
  if (s == "true") {
    *out = true;
  } else if (s == "false") {
    *out = false;
  } else {
    return KeyError(key, "expected true or false, got '" + s + "'");
  }
  return Status::Ok();
}

Status ReadString(const YAML::Node& n, const std::string& key, std::string* out) {
  if (!n.IsScalar()) return KeyError(key, "expected a string");
  *out = n.Scalar();
  return Status::Ok();
}

using Handler = std::function<Status(const YAML::Node&, const std::string& key)>;

// Applies `handlers` to every key of the map `node`; unknown and duplicate keys fail.
Status ReadMap(const YAML::Node& node, const std::string& prefix, const std::map<std::string, Handler>& handlers) {
  const std::string where = prefix.empty() ? "<top level>" : prefix;
  if (node.IsNull()) return Status::Ok();
  if (!node.IsMap()) return KeyError(where, "expected a mapping");
  std::set<std::string> seen;
  for (const auto& kv : node) {
    const std::string name = Scalar(kv.first);
    const std::string key = prefix.empty() ? name : prefix + "." + name;
    if (!seen.insert(name).second) return KeyError(key, "duplicate key");
    const auto it = handlers.find(name);
    if (it == handlers.end()) {
      std::string known;
      for (const auto& h : handlers) known += (known.empty() ? "" : ", ") + h.first;
      return KeyError(key, "unknown key (known keys of " + where + ": " + known + ")");
    }
    HDMAP_RETURN_IF_ERROR(it->second(kv.second, key));
  }
  return Status::Ok();
}

std::string Resolve(const std::string& path, const std::string& base_dir) {
  if (path.empty() || base_dir.empty() || fs::path(path).is_absolute()) return path;
  return (fs::path(base_dir) / path).lexically_normal().string();
}

Status Section(const YAML::Node& n, const std::string& key, const std::map<std::string, Handler>& h) {
  return ReadMap(n, key, h);
}

// `workers.pipeline`: the keys of workers::PipelineSettings, as nested sections.
Status ReadPipeline(const YAML::Node& n, const std::string& key, workers::PipelineConfig* cfg) {
  const std::vector<workers::PipelineSetting> settings = workers::PipelineSettings(cfg);
  auto leaf = [](const workers::PipelineSetting& s) -> Handler {
    return [&s](const YAML::Node& v, const std::string& k) -> Status {
      double value = 0;
      if (std::holds_alternative<bool*>(s.field)) {
        bool b = false;
        HDMAP_RETURN_IF_ERROR(ReadBool(v, k, &b));
        value = b ? 1 : 0;
      } else {
        const std::string t = Scalar(v);
        const auto [p, ec] = std::from_chars(t.data(), t.data() + t.size(), value);
        if (t.empty() || ec != std::errc() || p != t.data() + t.size()) {
          return KeyError(k, "'" + t + "' is not a number");
        }
      }
      Status st = s.Set(value);
      return st.ok() ? st : KeyError(k, st.message());
    };
  };
  std::map<std::string, std::map<std::string, Handler>> sections;
  std::map<std::string, Handler> top;
  for (const auto& s : settings) {
    const size_t dot = s.key.find('.');
    if (dot == std::string::npos) {
      top[s.key] = leaf(s);
    } else {
      sections[s.key.substr(0, dot)][s.key.substr(dot + 1)] = leaf(s);
    }
  }
  for (const auto& [name, handlers] : sections) {
    top[name] = [&h = handlers](const YAML::Node& v, const std::string& k) { return Section(v, k, h); };
  }
  HDMAP_RETURN_IF_ERROR(Section(n, key, top));
  return cfg->Validate().WithContext(key);
}

}  // namespace

Status ValidateServerConfig(const ServerConfig& c) {
  auto range = [](const std::string& key, auto v, auto lo, auto hi) -> Status {
    if (v < lo || v > hi) {
      return KeyError(key,
                      std::to_string(v) + " is out of range [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    }
    return Status::Ok();
  };
  if (c.listen_address.empty() || c.listen_address.find(':') == std::string::npos) {
    return KeyError("server.listen", "expected host:port, got '" + c.listen_address + "'");
  }
  HDMAP_RETURN_IF_ERROR(range("server.worker_threads", c.worker_threads, 1, 256));
  HDMAP_RETURN_IF_ERROR(range("server.shutdown_grace_ms", c.shutdown_grace_ms, int64_t{0}, int64_t{600000}));
  static const std::set<std::string> kLevels = {"trace", "debug", "info", "warn", "error", "off"};
  if (!kLevels.count(c.log_level)) {
    return KeyError("server.log_level", "'" + c.log_level + "' is not one of trace, debug, info, warn, error, off");
  }
  HDMAP_RETURN_IF_ERROR(range("server.tile_cache_bytes", c.tile_cache_bytes, uint64_t{0}, uint64_t{64} << 30));
  HDMAP_RETURN_IF_ERROR(range("server.health_probe_ms", c.health_probe_ms, int64_t{100}, int64_t{600000}));
  HDMAP_RETURN_IF_ERROR(range("http.session_max_age_s", c.http.session_max_age_s, int64_t{60}, int64_t{2592000}));
  HDMAP_RETURN_IF_ERROR(range("http.raster_cache_bytes", c.http.raster_cache_bytes, uint64_t{0}, uint64_t{16} << 30));
  if (!c.http.listen.empty() && c.http.listen == c.metrics.listen) {
    return KeyError("http.listen", "must differ from metrics.listen (the metrics port takes no token)");
  }
  HDMAP_RETURN_IF_ERROR(range("storage.busy_timeout_ms", c.storage.busy_timeout_ms, int64_t{1}, int64_t{600000}));
  HDMAP_RETURN_IF_ERROR(range("storage.database_connections", c.storage.database_connections, 1, 256));
  HDMAP_RETURN_IF_ERROR(
      range("storage.orphan_blob_grace_s", c.storage.orphan_blob_grace_s, int64_t{0}, int64_t{31536000}));
  HDMAP_RETURN_IF_ERROR(
      range("storage.blob_sweep_interval_s", c.storage.blob_sweep_interval_s, int64_t{60}, int64_t{604800}));
  HDMAP_RETURN_IF_ERROR(range("storage.s3.timeout_ms", c.storage.s3.timeout_ms, int64_t{100}, int64_t{600000}));
  if (!c.storage.s3.bucket.empty() && c.storage.s3.endpoint.empty()) {
    return KeyError("storage.s3.endpoint", "required with storage.s3.bucket");
  }
  if (c.storage.backend == StorageBackend::kEmbedded &&
      (!c.storage.database_url.empty() || !c.storage.database_url_file.empty())) {
    return KeyError(c.storage.database_url.empty() ? "storage.database_url_file" : "storage.database_url",
                    "a PostgreSQL database needs storage.backend: postgres");
  }
  if (!c.storage.database_url.empty() && !c.storage.database_url_file.empty()) {
    return KeyError("storage.database_url_file", "give storage.database_url or storage.database_url_file, not both");
  }
  if (c.tls.cert_file.empty() != c.tls.key_file.empty()) {
    return KeyError(c.tls.cert_file.empty() ? "tls.cert_file" : "tls.key_file",
                    "tls.cert_file and tls.key_file must be given together");
  }
  const auto& l = c.limits;
  HDMAP_RETURN_IF_ERROR(range("limits.max_message_bytes", l.max_message_bytes, uint64_t{64} << 10, uint64_t{1} << 30));
  HDMAP_RETURN_IF_ERROR(
      range("limits.max_chunk_bytes", l.max_chunk_bytes, uint64_t{1} << 10, l.max_message_bytes - (uint64_t{4} << 10)));
  HDMAP_RETURN_IF_ERROR(range("limits.max_points_per_frame", l.max_points_per_frame, uint64_t{1}, uint64_t{100000000}));
  HDMAP_RETURN_IF_ERROR(range("limits.max_frame_bytes", l.max_frame_bytes, uint64_t{1} << 10, (uint64_t{1} << 31) - 1));
  HDMAP_RETURN_IF_ERROR(range("limits.max_upload_bytes", l.max_upload_bytes, uint64_t{1} << 10, uint64_t{16} << 40));
  HDMAP_RETURN_IF_ERROR(range("limits.max_import_bytes", l.max_import_bytes, uint64_t{1} << 20, uint64_t{256} << 30));
  HDMAP_RETURN_IF_ERROR(range("limits.max_list_tiles", l.max_list_tiles, uint32_t{1}, uint32_t{10000000}));
  HDMAP_RETURN_IF_ERROR(range("limits.min_timestamp_ns", l.min_timestamp_ns, int64_t{0}, l.max_timestamp_ns - 1));
  HDMAP_RETURN_IF_ERROR(range("limits.max_timestamp_ns", l.max_timestamp_ns, l.min_timestamp_ns + 1,
                              int64_t{4102444800LL * 1000000000LL} * 2));
  HDMAP_RETURN_IF_ERROR(range("uploads.expire_after_s", c.uploads.expire_after_s, int64_t{1}, int64_t{31536000}));
  HDMAP_RETURN_IF_ERROR(range("uploads.sweep_interval_s", c.uploads.sweep_interval_s, int64_t{1}, int64_t{86400}));
  HDMAP_RETURN_IF_ERROR(range("uploads.checkpoint_interval_bytes", c.uploads.checkpoint_interval_bytes,
                              uint64_t{1} << 20, uint64_t{16} << 30));
  HDMAP_RETURN_IF_ERROR(range("watch.poll_interval_ms", c.watch.poll_interval_ms, int64_t{10}, int64_t{60000}));
  HDMAP_RETURN_IF_ERROR(range("workers.threads", c.workers.threads, 0, 64));
  HDMAP_RETURN_IF_ERROR(range("workers.concurrency", c.workers.concurrency, 1, 64));
  HDMAP_RETURN_IF_ERROR(range("workers.heartbeat_ms", c.workers.heartbeat_ms, int64_t{100},
                              std::max(int64_t{100}, c.workers.lease_ms / 2)));
  HDMAP_RETURN_IF_ERROR(range("workers.pipeline_threads", c.workers.pipeline_threads, 0, 256));
  HDMAP_RETURN_IF_ERROR(range("workers.lease_ms", c.workers.lease_ms, int64_t{1000}, int64_t{86400000}));
  HDMAP_RETURN_IF_ERROR(
      range("workers.tile_cache_bytes", c.workers.tile_cache_bytes, uint64_t{1} << 20, uint64_t{1} << 40));
  return Status::Ok();
}

Result<ServerConfig> ParseServerConfig(std::string_view yaml_text, const std::string& source,
                                       const std::string& base_dir) {
  YAML::Node root;
  try {
    root = YAML::Load(std::string(yaml_text));
  } catch (const YAML::Exception& e) {
    return Status::InvalidArgument(source + ": not valid YAML: " + e.what());
  }
  ServerConfig c;
  std::string tmp;
  auto path_into = [&](std::string* field) {
    return [field, &base_dir](const YAML::Node& n, const std::string& k) {
      HDMAP_RETURN_IF_ERROR(ReadString(n, k, field));
      *field = Resolve(*field, base_dir);
      return Status::Ok();
    };
  };
  const int64_t kI64Max = std::numeric_limits<int64_t>::max();
  const uint64_t kU64Max = std::numeric_limits<uint64_t>::max();
  auto& l = c.limits;
  const std::map<std::string, Handler> top = {
      {"server",
       [&](const YAML::Node& n, const std::string& k) {
         return Section(
             n, k,
             {{"listen",
               [&](const YAML::Node& v, const std::string& kk) { return ReadString(v, kk, &c.listen_address); }},
              {"worker_threads",
               [&](const YAML::Node& v, const std::string& kk) { return ReadInt(v, kk, 1, 256, &c.worker_threads); }},
              {"shutdown_grace_ms",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<int64_t>(v, kk, 0, 600000, &c.shutdown_grace_ms);
               }},
              {"log_level",
               [&](const YAML::Node& v, const std::string& kk) { return ReadString(v, kk, &c.log_level); }},
              {"tile_cache_bytes",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<uint64_t>(v, kk, 0, kU64Max, &c.tile_cache_bytes);
               }},
              {"health_probe_ms", [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<int64_t>(v, kk, 0, kI64Max, &c.health_probe_ms);
               }}});
       }},
      {"storage",
       [&](const YAML::Node& n, const std::string& k) {
         return Section(
             n, k,
             {{"backend",
               [&](const YAML::Node& v, const std::string& kk) -> Status {
                 std::string b;
                 HDMAP_RETURN_IF_ERROR(ReadString(v, kk, &b));
                 if (b == "embedded") {
                   c.storage.backend = StorageBackend::kEmbedded;
                 } else if (b == "postgres") {
                   c.storage.backend = StorageBackend::kPostgres;
                 } else {
                   return KeyError(kk, "'" + b + "' is not a backend: embedded or postgres");
                 }
                 return Status::Ok();
               }},
              {"root", path_into(&c.storage.root)},
              {"fsync", [&](const YAML::Node& v, const std::string& kk) { return ReadBool(v, kk, &c.storage.fsync); }},
              {"busy_timeout_ms",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<int64_t>(v, kk, 1, 600000, &c.storage.busy_timeout_ms);
               }},
              {"database_url",
               [&](const YAML::Node& v, const std::string& kk) { return ReadString(v, kk, &c.storage.database_url); }},
              {"database_url_file", path_into(&c.storage.database_url_file)},
              {"database_connections",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<int>(v, kk, 1, 256, &c.storage.database_connections);
               }},
              {"orphan_blob_grace_s",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<int64_t>(v, kk, 0, kI64Max, &c.storage.orphan_blob_grace_s);
               }},
              {"blob_sweep_interval_s",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<int64_t>(v, kk, 0, kI64Max, &c.storage.blob_sweep_interval_s);
               }},
              {"s3", [&](const YAML::Node& v, const std::string& kk) {
                 S3StorageConfig& s3 = c.storage.s3;
                 auto str = [](std::string* f) {
                   return [f](const YAML::Node& x, const std::string& k3) { return ReadString(x, k3, f); };
                 };
                 auto flag = [](bool* f) {
                   return [f](const YAML::Node& x, const std::string& k3) { return ReadBool(x, k3, f); };
                 };
                 return Section(v, kk,
                                {{"endpoint", str(&s3.endpoint)},
                                 {"region", str(&s3.region)},
                                 {"bucket", str(&s3.bucket)},
                                 {"prefix", str(&s3.prefix)},
                                 {"path_style", flag(&s3.path_style)},
                                 {"create_bucket", flag(&s3.create_bucket)},
                                 {"access_key", str(&s3.access_key)},
                                 {"secret_key_file", path_into(&s3.secret_key_file)},
                                 {"timeout_ms", [&](const YAML::Node& x, const std::string& k3) {
                                    return ReadInt<int64_t>(x, k3, 100, 600000, &s3.timeout_ms);
                                  }}});
               }}});
       }},
      {"auth",
       [&](const YAML::Node& n, const std::string& k) {
         return Section(
             n, k,
             {{"enabled", [&](const YAML::Node& v, const std::string& kk) { return ReadBool(v, kk, &c.auth.enabled); }},
              {"tokens_file", path_into(&c.auth.tokens_file)}});
       }},
      {"tls",
       [&](const YAML::Node& n, const std::string& k) {
         return Section(n, k, {{"cert_file", path_into(&c.tls.cert_file)}, {"key_file", path_into(&c.tls.key_file)}});
       }},
      {"limits",
       [&](const YAML::Node& n, const std::string& k) {
         auto u64 = [&](uint64_t* f) {
           return [f, kU64Max](const YAML::Node& v, const std::string& kk) {
             return ReadInt<uint64_t>(v, kk, 0, kU64Max, f);
           };
         };
         auto i64 = [&](int64_t* f) {
           return [f, kI64Max](const YAML::Node& v, const std::string& kk) {
             return ReadInt<int64_t>(v, kk, 0, kI64Max, f);
           };
         };
         return Section(n, k,
                        {{"max_message_bytes", u64(&l.max_message_bytes)},
                         {"max_chunk_bytes", u64(&l.max_chunk_bytes)},
                         {"max_points_per_frame", u64(&l.max_points_per_frame)},
                         {"max_frame_bytes", u64(&l.max_frame_bytes)},
                         {"max_upload_bytes", u64(&l.max_upload_bytes)},
                         {"max_import_bytes", u64(&l.max_import_bytes)},
                         {"max_list_tiles",
                          [&](const YAML::Node& v, const std::string& kk) {
                            return ReadInt<uint32_t>(v, kk, 0, 4294967295u, &l.max_list_tiles);
                          }},
                         {"min_timestamp_ns", i64(&l.min_timestamp_ns)},
                         {"max_timestamp_ns", i64(&l.max_timestamp_ns)}});
       }},
      {"uploads",
       [&](const YAML::Node& n, const std::string& k) {
         return Section(n, k,
                        {{"expire_after_s",
                          [&](const YAML::Node& v, const std::string& kk) {
                            return ReadInt<int64_t>(v, kk, 0, kI64Max, &c.uploads.expire_after_s);
                          }},
                         {"sweep_interval_s",
                          [&](const YAML::Node& v, const std::string& kk) {
                            return ReadInt<int64_t>(v, kk, 0, kI64Max, &c.uploads.sweep_interval_s);
                          }},
                         {"checkpoint_interval_bytes", [&](const YAML::Node& v, const std::string& kk) {
                            return ReadInt<uint64_t>(v, kk, 0, kU64Max, &c.uploads.checkpoint_interval_bytes);
                          }}});
       }},
      {"metrics",
       [&](const YAML::Node& n, const std::string& k) {
         return Section(n, k, {{"listen", [&](const YAML::Node& v, const std::string& kk) {
                                  return ReadString(v, kk, &c.metrics.listen);
                                }}});
       }},
      {"http",
       [&](const YAML::Node& n, const std::string& k) {
         return Section(
             n, k,
             {{"listen", [&](const YAML::Node& v, const std::string& kk) { return ReadString(v, kk, &c.http.listen); }},
              {"session_max_age_s",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<int64_t>(v, kk, 60, 2592000, &c.http.session_max_age_s);
               }},
              {"raster_cache_bytes", [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<uint64_t>(v, kk, 0, 16ull << 30, &c.http.raster_cache_bytes);
               }}});
       }},
      {"watch",
       [&](const YAML::Node& n, const std::string& k) {
         return Section(n, k, {{"poll_interval_ms", [&](const YAML::Node& v, const std::string& kk) {
                                  return ReadInt<int64_t>(v, kk, 0, kI64Max, &c.watch.poll_interval_ms);
                                }}});
       }},
      {"workers",
       [&](const YAML::Node& n, const std::string& k) {
         return Section(
             n, k,
             {{"threads", [&](const YAML::Node& v,
                              const std::string& kk) { return ReadInt(v, kk, 0, 1 << 20, &c.workers.threads); }},
              {"concurrency",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt(v, kk, 0, 1 << 20, &c.workers.concurrency);
               }},
              {"heartbeat_ms",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<int64_t>(v, kk, 0, kI64Max, &c.workers.heartbeat_ms);
               }},
              {"pipeline_threads",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt(v, kk, 0, 1 << 20, &c.workers.pipeline_threads);
               }},
              {"lease_ms",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<int64_t>(v, kk, 0, kI64Max, &c.workers.lease_ms);
               }},
              {"tile_cache_bytes",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadInt<uint64_t>(v, kk, 0, kU64Max, &c.workers.tile_cache_bytes);
               }},
              {"score_truth_labels",
               [&](const YAML::Node& v, const std::string& kk) {
                 return ReadBool(v, kk, &c.workers.score_truth_labels);
               }},
              {"pipeline",
               [&](const YAML::Node& v, const std::string& kk) { return ReadPipeline(v, kk, &c.workers.pipeline); }}});
       }},
  };
  Status s;
  try {
    s = ReadMap(root, "", top);
  } catch (const YAML::Exception& e) {
    return Status::InvalidArgument(source + ": " + e.what());
  }
  if (!s.ok()) return s.WithContext(source);
  HDMAP_RETURN_IF_ERROR(ValidateServerConfig(c).WithContext(source));
  return c;
}

workers::WorkerConfig MakeWorkerConfig(const WorkersConfig& w, std::string worker_id) {
  workers::WorkerConfig wc;
  wc.worker_id = std::move(worker_id);
  wc.lease_ms = w.lease_ms;
  wc.heartbeat_ms = w.heartbeat_ms;
  wc.pipeline = w.pipeline;
  wc.pipeline.num_threads = w.pipeline_threads;
  wc.pipeline.tile_cache_bytes = w.tile_cache_bytes;
  wc.score_truth_labels = w.score_truth_labels;
  return wc;
}

// A secret: the contents of `file` (surrounding whitespace dropped), else the environment
// variable `env`, else "". Errors name `key` (the file's), never the value.
Result<std::string> ResolveSecret(const std::string& key, const std::string& file, const char* env) {
  if (!file.empty()) {
    std::ifstream in(file, std::ios::binary);
    if (!in) return KeyError(key, file + ": cannot open");
    std::ostringstream ss;
    ss << in.rdbuf();
    std::string v = ss.str();
    const size_t b = v.find_first_not_of(" \t\r\n");
    const size_t e = v.find_last_not_of(" \t\r\n");
    v = b == std::string::npos ? std::string() : v.substr(b, e - b + 1);
    if (v.empty()) return KeyError(key, file + ": empty");
    return v;
  }
  const char* value = std::getenv(env);
  return std::string(value != nullptr ? value : "");
}

Result<std::string> ResolveDatabaseUrl(const StorageConfig& s) {
  if (s.backend == StorageBackend::kEmbedded) return std::string();  // HDMAP_DATABASE_URL is not read
  if (!s.database_url.empty()) return s.database_url;
  HDMAP_ASSIGN_OR_RETURN(std::string url,
                         ResolveSecret("storage.database_url_file", s.database_url_file, "HDMAP_DATABASE_URL"));
  if (url.empty()) {
    return KeyError("storage.database_url",
                    "storage.backend is postgres: give storage.database_url, storage.database_url_file or the "
                    "environment variable HDMAP_DATABASE_URL");
  }
  return url;
}

Result<storage::S3Config> ResolveS3(const S3StorageConfig& s) {
  storage::S3Config o = s;  // the settings; the credentials below
  if (s.bucket.empty()) return o;
  if (o.access_key.empty()) {
    HDMAP_ASSIGN_OR_RETURN(o.access_key, ResolveSecret("storage.s3.access_key", "", "AWS_ACCESS_KEY_ID"));
  }
  if (o.secret_key.empty()) {  // only code sets it directly: the YAML has no key for it
    HDMAP_ASSIGN_OR_RETURN(o.secret_key,
                           ResolveSecret("storage.s3.secret_key_file", s.secret_key_file, "AWS_SECRET_ACCESS_KEY"));
  }
  if (o.access_key.empty()) return KeyError("storage.s3.access_key", "not set (nor AWS_ACCESS_KEY_ID)");
  if (o.secret_key.empty()) return KeyError("storage.s3.secret_key_file", "not set (nor AWS_SECRET_ACCESS_KEY)");
  return o;
}

Result<storage::EmbeddedStoreConfig> MakeStoreConfig(const ServerConfig& c) {
  storage::EmbeddedStoreConfig sc;
  HDMAP_ASSIGN_OR_RETURN(sc.database_url, ResolveDatabaseUrl(c.storage));
  sc.database_connections = c.storage.database_connections;
  HDMAP_ASSIGN_OR_RETURN(sc.blobs_s3, ResolveS3(c.storage.s3));
  sc.root = c.storage.root;
  sc.fsync = c.storage.fsync;
  sc.busy_timeout_ms = c.storage.busy_timeout_ms;
  sc.max_upload_bytes = c.limits.max_upload_bytes;
  return sc;
}

Result<ServerConfig> LoadServerConfig(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(path + ": cannot open the config file");
  std::ostringstream ss;
  ss << in.rdbuf();
  const std::string base = fs::absolute(fs::path(path)).parent_path().string();
  return ParseServerConfig(ss.str(), path, base);
}

Result<ServerConfig> LoadServerConfigWith(const std::string& path,
                                          const std::function<void(ServerConfig&)>& overrides) {
  ServerConfig config;
  if (!path.empty()) {
    HDMAP_ASSIGN_OR_RETURN(config, LoadServerConfig(path));
  }
  if (overrides) overrides(config);
  HDMAP_RETURN_IF_ERROR(ValidateServerConfig(config));
  return config;
}

}  // namespace hdmap::server
