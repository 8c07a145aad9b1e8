// ASCII lower-casing and the one ISO 8601 UTC time format.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <regex>

#include "core/clock.h"
#include "core/text.h"

namespace lensqc {
namespace {

TEST(AsciiLower, MapsOnlyAsciiLetters) {
  EXPECT_EQ(AsciiLower(".STEP"), ".step");
  EXPECT_EQ(AsciiLower("Lens_ID-42 X"), "lens_id-42 x");
  EXPECT_EQ(AsciiLower(""), "");
  // UTF-8 bytes pass through unchanged ("Ä" stays "Ä").
  EXPECT_EQ(AsciiLower("\xC3\x84Z"), "\xC3\x84z");
}

TEST(Fixed, DecimalsInTheCLocaleAndADashForNoFigure) {
  EXPECT_EQ(Fixed(0.38849, 3), "0.388");
  EXPECT_EQ(Fixed(-2.5, 1), "-2.5");
  EXPECT_EQ(Fixed(12.0, 0), "12");
  // No "-0.000" on a report page: a negative value that rounds to zero has no sign.
  EXPECT_EQ(Fixed(-0.0001, 3), "0.000");
  EXPECT_EQ(Fixed(-0.0, 1), "0.0");
  EXPECT_EQ(Fixed(-0.4, 0), "0");
  EXPECT_EQ(Fixed(-0.0005, 3), "-0.001");
  EXPECT_EQ(Fixed(std::nan(""), 3), "-");
  EXPECT_EQ(Fixed(INFINITY, 2), "-");
  EXPECT_EQ(Fixed(1e300, 2).size(), 304u);
}

TEST(IsoUtc, FormatsAKnownInstant) {
  // 2026-12-14 09:30:00 UTC is 1797240600 s after the epoch.
  const auto t = std::chrono::system_clock::time_point(std::chrono::seconds(1797240600));
  EXPECT_EQ(IsoUtc(t), "2026-12-14T09:30:00Z");
  EXPECT_EQ(IsoUtc(std::chrono::system_clock::time_point{}), "1970-01-01T00:00:00Z");
}

TEST(IsoUtc, NowHasTheSameShape) {
  EXPECT_TRUE(std::regex_match(UtcNowIso(), std::regex(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ)")));
}

}  // namespace
}  // namespace lensqc
