// SHA-256 (OpenSSL EVP), hex output (internal to hdmap_storage).
#pragma once

#include <memory>
#include <string>
#include <string_view>

namespace hdmap::storage {

class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void Update(std::string_view bytes);
  /// Lower-case hex of the digest; the object is reset afterwards.
  std::string FinalHex();

 private:
  struct Ctx;
  std::unique_ptr<Ctx> ctx_;
};

/// Lower-case hex SHA-256 of `bytes`.
std::string Sha256Hex(std::string_view bytes);

/// 64 lower- or upper-case hex digits?
bool IsSha256Hex(std::string_view s);

}  // namespace hdmap::storage
