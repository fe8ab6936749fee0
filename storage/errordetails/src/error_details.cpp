#include "hdmap/errordetails/error_details.hpp"

#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"

#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>

namespace hdmap::errordetails {
namespace {

// Map fields serialize in hash order unless asked not to: the same error gives the same bytes.
std::string Deterministic(const google::protobuf::Message& m) {
  std::string out;
  {
    google::protobuf::io::StringOutputStream sos(&out);
    google::protobuf::io::CodedOutputStream cos(&sos);
    cos.SetSerializationDeterministic(true);
    m.SerializeToCodedStream(&cos);
  }
  return out;
}

void Pack(const google::protobuf::Message& m, google::protobuf::Any* any) {
  any->set_type_url("type.googleapis.com/" + m.GetDescriptor()->full_name());
  any->set_value(Deterministic(m));
}

}  // namespace

std::string Encode(const Status& s, int64_t default_retry_ms) {
  if (s.ok()) return "";
  const ErrorDetail none;
  const ErrorDetail& d = s.detail() ? *s.detail() : none;
  google::rpc::Status st;
  st.set_code(static_cast<int32_t>(s.code()));
  st.set_message(s.message());
  google::rpc::ErrorInfo info;
  info.set_reason(d.reason.empty() ? std::string(StatusCodeName(s.code())) : d.reason);
  info.set_domain(std::string(kErrorDomain));
  if (!d.field.empty()) (*info.mutable_metadata())["field"] = d.field;
  if (!d.resource_type.empty()) {
    (*info.mutable_metadata())["resource_type"] = d.resource_type;
    (*info.mutable_metadata())["resource_name"] = d.resource_name;
  }
  Pack(info, st.add_details());
  if (!d.field.empty()) {
    google::rpc::BadRequest bad;
    auto* v = bad.add_field_violations();
    v->set_field(d.field);
    v->set_description(s.message());
    Pack(bad, st.add_details());
  }
  if (!d.resource_type.empty()) {
    google::rpc::ResourceInfo res;
    res.set_resource_type(d.resource_type);
    res.set_resource_name(d.resource_name);
    res.set_description(s.message());
    Pack(res, st.add_details());
  }
  const int64_t retry_ms = d.retry_after_ms > 0 ? d.retry_after_ms : default_retry_ms;
  if ((s.code() == StatusCode::kUnavailable || s.code() == StatusCode::kResourceExhausted) && retry_ms > 0) {
    google::rpc::RetryInfo retry;
    retry.mutable_retry_delay()->set_seconds(retry_ms / 1000);
    retry.mutable_retry_delay()->set_nanos(static_cast<int32_t>((retry_ms % 1000) * 1000000));
    Pack(retry, st.add_details());
  }
  return Deterministic(st);
}

std::optional<ErrorDetail> Decode(std::string_view bytes, int* code) {
  if (bytes.empty()) return std::nullopt;
  google::rpc::Status st;
  if (!st.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) return std::nullopt;
  if (code) *code = st.code();
  ErrorDetail d;
  for (const auto& any : st.details()) {
    if (google::rpc::ErrorInfo info; any.Is<google::rpc::ErrorInfo>() && any.UnpackTo(&info)) {
      if (info.domain() == kErrorDomain) d.reason = info.reason();
    } else if (google::rpc::BadRequest bad; any.Is<google::rpc::BadRequest>() && any.UnpackTo(&bad)) {
      if (bad.field_violations_size() > 0) d.field = bad.field_violations(0).field();
    } else if (google::rpc::ResourceInfo res; any.Is<google::rpc::ResourceInfo>() && any.UnpackTo(&res)) {
      if (!res.resource_type().empty()) {  // a name without a type names nothing
        d.resource_type = res.resource_type();
        d.resource_name = res.resource_name();
      }
    } else if (google::rpc::RetryInfo retry; any.Is<google::rpc::RetryInfo>() && any.UnpackTo(&retry)) {
      const auto& delay = retry.retry_delay();
      if (delay.seconds() >= 0 && delay.seconds() < 86400 * 365 && delay.nanos() >= 0 && delay.nanos() < 1000000000) {
        d.retry_after_ms = delay.seconds() * 1000 + delay.nanos() / 1000000;
      }
    }
  }
  return d;
}

}  // namespace hdmap::errordetails
