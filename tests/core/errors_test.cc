// Error messages are one printable line, whatever bytes the user's file held.
#include "core/errors.h"

#include <gtest/gtest.h>

namespace lensqc {
namespace {

TEST(PrintableText, KeepsTextAndValidUtf8) {
  EXPECT_EQ(PrintableText("lens.xyz:3: field 2 ('abc') is not a number"),
            "lens.xyz:3: field 2 ('abc') is not a number");
  EXPECT_EQ(PrintableText("Gl\xc3\xa4ser \xc2\xb5m \xe2\x82\xac \xf0\x9f\x94\x8d"),
            "Gl\xc3\xa4ser \xc2\xb5m \xe2\x82\xac \xf0\x9f\x94\x8d");
}

TEST(PrintableText, EscapesControlsAndInvalidBytes) {
  EXPECT_EQ(PrintableText("a\nb\rc\td\x01\x7f"), "a\\x0ab\\x0dc\\x09d\\x01\\x7f");
  EXPECT_EQ(PrintableText("\x91 \xff \xc0\xaf \xed\xa0\x80 \xe2\x82"),
            "\\x91 \\xff \\xc0\\xaf \\xed\\xa0\\x80 \\xe2\\x82");
  EXPECT_EQ(PrintableText(std::string("nul\0here", 8)), "nul\\x00here");
}

TEST(Error, MessageIsPrintable) {
  const InvalidInputError e("m.xyz:1: field 1 ('\x91\n') is not a number");
  EXPECT_STREQ(e.what(), "m.xyz:1: field 1 ('\\x91\\x0a') is not a number");
}

}  // namespace
}  // namespace lensqc
