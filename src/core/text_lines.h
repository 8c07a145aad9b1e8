// Lines of a text file held in memory, for every text reader (point files, PLY headers, the batch
// manifest): "\n", "\r\n" and a lone "\r" (old Mac software, some instrument exports) each end a
// line, and a UTF-8 byte-order mark at the start (as spreadsheet programs write CSV) is skipped,
// so neither ever reaches a field or a message.
#pragma once

#include <cstddef>
#include <string_view>

namespace lensqc {

inline constexpr std::string_view kUtf8Bom = "\xEF\xBB\xBF";

// Iterates over the lines of `data` from `offset` (a BOM is skipped at offset 0), numbering them
// from lines_before + 1. A line never includes its end.
class TextLines {
 public:
  explicit TextLines(std::string_view data, size_t offset = 0, long lines_before = 0)
      : data_(data), pos_(offset), number_(lines_before) {
    if (pos_ == 0 && data_.substr(0, kUtf8Bom.size()) == kUtf8Bom) pos_ = kUtf8Bom.size();
  }
  bool Next(std::string_view* line) {
    if (pos_ >= data_.size()) return false;
    const size_t end = data_.find_first_of("\r\n", pos_);
    if (end == std::string_view::npos) {
      *line = data_.substr(pos_);
      pos_ = data_.size();
    } else {
      *line = data_.substr(pos_, end - pos_);
      const bool crlf = data_[end] == '\r' && end + 1 < data_.size() && data_[end + 1] == '\n';
      pos_ = end + (crlf ? 2 : 1);
    }
    ++number_;
    return true;
  }
  long number() const { return number_; }   // of the line Next gave last
  size_t position() const { return pos_; }  // byte offset after that line's end

 private:
  std::string_view data_;
  size_t pos_ = 0;
  long number_ = 0;
};

}  // namespace lensqc
