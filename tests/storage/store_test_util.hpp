// gtest helpers for the embedded-store tests (the fixtures themselves: store_fixtures.hpp).
#pragma once

#include <gtest/gtest.h>

#include "store_fixtures.hpp"
#include "testing/temp_dir.hpp"

#define HDMAP_ASSERT_OK(expr)                                           \
  do {                                                                  \
    const ::hdmap::Status hdmap_s_ = (expr);                            \
    ASSERT_TRUE(hdmap_s_.ok()) << #expr << ": " << hdmap_s_.ToString(); \
  } while (false)

#define HDMAP_EXPECT_CODE(expr, code_)                                                              \
  do {                                                                                              \
    const ::hdmap::Status hdmap_s_ = (expr);                                                        \
    EXPECT_EQ(hdmap_s_.code(), ::hdmap::StatusCode::code_) << #expr << ": " << hdmap_s_.ToString(); \
  } while (false)
