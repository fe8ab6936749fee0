// Token auth: the hashed tokens file (strict), bearer parsing, SHA-256, and the role matrix.
#include <gtest/gtest.h>

#include "hdmap/server/auth.hpp"

namespace {

using hdmap::StatusCode;
using namespace hdmap::server;

TEST(Auth, Sha256MatchesTheKnownVector) {
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
}

TEST(Auth, TokensFileAuthenticatesByHashOnly) {
  const std::string yaml =
      "tokens:\n  - name: v\n    role: vehicle\n    vehicle_id: car-1\n    sha256: " + Sha256Hex("s3cret") +
      "\n  - {name: r, role: reader, sha256: " + Sha256Hex("other") + "}\n";
  auto store = TokenStore::Parse(yaml);
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  EXPECT_EQ(store->size(), 2u);
  auto p = store->Authenticate("s3cret");
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->name, "v");
  EXPECT_EQ(p->role, Role::kVehicle);
  EXPECT_EQ(p->vehicle_id, "car-1");
  EXPECT_EQ(store->Authenticate("s3cre").status().code(), StatusCode::kUnauthenticated);
  // The file holds hashes: presenting the hash itself is not the token.
  EXPECT_EQ(store->Authenticate(Sha256Hex("s3cret")).status().code(), StatusCode::kUnauthenticated);
}

TEST(Auth, BadTokensFilesFailNamingTheEntry) {
  const std::string h = Sha256Hex("x");
  struct Case {
    std::string yaml, needle;
  } cases[] = {
      {"tokens:\n  - {name: a, role: pilot, sha256: " + h + "}\n", "tokens[0].role"},
      {"tokens:\n  - {name: a, role: vehicle, sha256: " + h + "}\n", "tokens[0].vehicle_id"},
      {"tokens:\n  - {name: a, role: reader, vehicle_id: c, sha256: " + h + "}\n", "tokens[0].vehicle_id"},
      {"tokens:\n  - {name: a, role: reader, sha256: ABC}\n", "tokens[0].sha256"},
      {"tokens:\n  - {name: a, role: reader, sha256: " + h + ", colour: red}\n", "tokens[0].colour"},
      {"tokens:\n  - {role: reader, sha256: " + h + "}\n", "tokens[0].name"},
      {"tokens:\n  - {name: a, role: reader, sha256: " + h + "}\n  - {name: a, role: admin, sha256: " + Sha256Hex("y") +
           "}\n",
       "tokens[1].name"},
      {"tokens:\n  - {name: a, role: reader, sha256: " + h + "}\n  - {name: b, role: admin, sha256: " + h + "}\n",
       "tokens[1].sha256"},
      {"tokenz: []\n", "tokenz"},
  };
  for (const auto& c : cases) {
    auto r = TokenStore::Parse(c.yaml);
    ASSERT_EQ(r.status().code(), StatusCode::kInvalidArgument) << c.yaml;
    EXPECT_NE(r.status().message().find(c.needle), std::string::npos) << c.yaml << " -> " << r.status().message();
  }
}

TEST(Auth, BearerTokenParsing) {
  EXPECT_EQ(*BearerToken("Bearer abc"), "abc");
  EXPECT_EQ(*BearerToken("bearer  abc "), "abc");
  EXPECT_EQ(BearerToken("").status().code(), StatusCode::kUnauthenticated);
  EXPECT_EQ(BearerToken("Basic abc").status().code(), StatusCode::kUnauthenticated);
  EXPECT_EQ(BearerToken("Bearer    ").status().code(), StatusCode::kUnauthenticated);
}

TEST(Auth, RoleMatrixFollowsTheDocumentedRoles) {
  // docs/api.md "Roles": admin everything; reader map info, tiles and change regions (to look, not
  // review); vehicle uploads + own jobs.
  for (int i = 0; i < kNumRpcs; ++i) EXPECT_TRUE(RoleAllows(Role::kAdmin, static_cast<Rpc>(i))) << i;
  EXPECT_TRUE(RoleAllows(Role::kReader, Rpc::kGetTile));
  EXPECT_TRUE(RoleAllows(Role::kReader, Rpc::kGetMapInfo));
  EXPECT_TRUE(RoleAllows(Role::kReader, Rpc::kListChangeReports));
  EXPECT_FALSE(RoleAllows(Role::kReader, Rpc::kReviewChange));
  EXPECT_FALSE(RoleAllows(Role::kReader, Rpc::kListJobs));
  EXPECT_FALSE(RoleAllows(Role::kReader, Rpc::kUploadDriveLog));
  EXPECT_TRUE(RoleAllows(Role::kVehicle, Rpc::kUploadDriveLog));
  EXPECT_TRUE(RoleAllows(Role::kVehicle, Rpc::kWatchJob));
  EXPECT_FALSE(RoleAllows(Role::kVehicle, Rpc::kCancelJob));
  EXPECT_FALSE(RoleAllows(Role::kVehicle, Rpc::kGetTile));
  EXPECT_TRUE(RoleAllows(Role::kEngineer, Rpc::kReviewChange));
  EXPECT_FALSE(RoleAllows(Role::kEngineer, Rpc::kCreateMap));
  EXPECT_FALSE(RoleAllows(Role::kEngineer, Rpc::kUploadDriveLog));
  Principal p{"bob", Role::kReader, ""};
  auto s = Authorize(p, Rpc::kReviewChange);
  EXPECT_EQ(s.code(), StatusCode::kPermissionDenied);
  EXPECT_NE(s.message().find("ReviewChange"), std::string::npos);
}

}  // namespace
