// hdmap::client::InspectLogFile: what a vehicle's uploader learns from a log file before it
// uploads it, read through storage/log's framing; damaged and foreign files are refused.
#include <gtest/gtest.h>

#include <fstream>

#include "hdmap/client/map_client.hpp"
#include "hdmap/digest/sha256.hpp"
#include "hdmap/storage/log/log_writer.hpp"
#include "storage/log_test_util.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::client {
namespace {

using hdmap::testing::MakeFrame;
using hdmap::testing::MakeHeader;
using hdmap::testing::ReadFileBytes;
using hdmap::testing::WriteFileBytes;

std::string WriteLog(const std::string& path, size_t frames) {
  auto w = storage::LogWriter::Open(path);
  EXPECT_TRUE(w.ok()) << w.status().ToString();
  EXPECT_TRUE((*w)->WriteHeader(MakeHeader()).ok());
  for (size_t i = 0; i < frames; ++i) EXPECT_TRUE((*w)->WriteFrame(MakeFrame(i, 50)).ok());
  EXPECT_TRUE((*w)->Close().ok());
  return ReadFileBytes(path);
}

TEST(InspectLogFile, ReadsTheHeaderAndHashesTheWholeFile) {
  hdmap::testing::TempDir tmp;
  const std::string path = tmp.path() + "/a.hdlog";
  const std::string bytes = WriteLog(path, 4);
  auto info = InspectLogFile(path);
  ASSERT_TRUE(info.ok()) << info.status().ToString();
  EXPECT_EQ(info->log_id, MakeHeader().log_id());
  EXPECT_EQ(info->vehicle_id, MakeHeader().vehicle_id());
  EXPECT_EQ(info->map_id, MakeHeader().map_id());
  EXPECT_EQ(info->size_bytes, bytes.size());
  EXPECT_EQ(info->sha256_hex, digest::Sha256Hex(bytes));
}

TEST(InspectLogFile, ForeignDamagedAndTruncatedFilesAreRefused) {
  hdmap::testing::TempDir tmp;
  const std::string good = WriteLog(tmp.path() + "/good.hdlog", 2);
  const std::string path = tmp.path() + "/bad.hdlog";
  const auto inspect = [&](const std::string& bytes) {
    WriteFileBytes(path, bytes);
    return InspectLogFile(path).status();
  };
  EXPECT_EQ(InspectLogFile(tmp.path() + "/none.hdlog").status().code(), StatusCode::kNotFound);
  Status s = inspect("PK\x03\x04 a zip file, not a drive log");
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("bad magic"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find(path), std::string::npos) << s.message();
  EXPECT_EQ(inspect(hdmap::testing::FileHeaderBytes(7)).code(), StatusCode::kUnimplemented);  // a newer format
  std::string flipped = good;
  flipped[40] ^= 0x01;  // inside the header chunk's payload
  s = inspect(flipped);
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("crc mismatch (payload)"), std::string::npos) << s.message();
  for (size_t cut : {0u, 10u, 16u, 31u, 40u}) {
    EXPECT_EQ(inspect(good.substr(0, cut)).code(), StatusCode::kDataLoss) << cut;
  }
  // A first chunk that is a frame, not the header.
  const std::string frame_first =
      hdmap::testing::FileHeaderBytes() + hdmap::testing::ChunkBytes(2, MakeFrame(0, 5).SerializeAsString());
  s = inspect(frame_first);
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("not a header"), std::string::npos) << s.message();
}

}  // namespace
}  // namespace hdmap::client
