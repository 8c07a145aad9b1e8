#include "core/text.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <locale>
#include <sstream>

namespace lensqc {

std::string AsciiLower(std::string_view text) {
  std::string out(text);
  for (char& c : out)
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
  return out;
}

std::string Fixed(double v, int decimals) {
  if (!std::isfinite(v)) return "-";
  char buffer[400];  // 1e308 with 80 decimals fits
  const auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, v, std::chars_format::fixed,
                                       std::clamp(decimals, 0, 80));
  if (ec != std::errc()) return "-";
  std::string text(buffer, end);
  // A negative value that rounds to zero reads as zero ("0.000", not "-0.000").
  if (text[0] == '-' && text.find_first_not_of("0.", 1) == std::string::npos) text.erase(0, 1);
  return text;
}

std::string Percent(double fraction) {
  std::ostringstream out;
  out.imbue(std::locale::classic());
  out << std::round(fraction * 1000.0) / 10.0 << " %";
  return out.str();
}

}  // namespace lensqc
