// ASCII text helpers: file extensions, column names and ids compare without regard to case.
#pragma once

#include <string>
#include <string_view>

namespace lensqc {

// `text` with A-Z mapped to a-z; every other byte (UTF-8 included) unchanged, whatever the locale.
std::string AsciiLower(std::string_view text);

// `v` with exactly `decimals` digits after the point ("0.388"), in the C locale; "-" for NaN or
// infinity (a figure that was not computed), as reports and log lines show it. A value that rounds
// to zero has no sign ("0.000" for -0.0001).
std::string Fixed(double v, int decimals);

// A fraction as a percentage to 0.1 % without trailing zeros ("12.3 %", "95 %"), as the check's
// messages give coverage and on-design shares.
std::string Percent(double fraction);

}  // namespace lensqc
