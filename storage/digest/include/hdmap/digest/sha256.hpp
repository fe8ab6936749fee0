/// @file sha256.hpp
/// @brief SHA-256 (OpenSSL EVP) in lower-case hex: the one implementation for drive-log and blob
/// hashes (storage), API-token hashes (server) and the client's upload hash. Streaming (Sha256)
/// or one shot (Sha256Hex). A Sha256 object is used by one thread at a time.
#pragma once

#include <memory>
#include <string>
#include <string_view>

namespace hdmap::digest {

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

/// 64 hex digits, lower or upper case (what a client may send).
bool IsSha256Hex(std::string_view s);
/// 64 lower-case hex digits (what Sha256Hex writes, and what stored hashes must be).
bool IsLowerSha256Hex(std::string_view s);

}  // namespace hdmap::digest
