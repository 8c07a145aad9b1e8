// Typed errors of lensqc. Invalid input and I/O problems are exceptions; expected outcomes of an
// algorithm (did not converge, too little overlap) are values in its result struct instead.
#pragma once

#include <stdexcept>
#include <string>
#include <string_view>

namespace lensqc {

// `text` made safe to print on one line and to store as JSON: control characters (newlines
// included) and bytes that are not valid UTF-8 become "\xNN". Messages quote the user's bytes.
std::string PrintableText(const std::string& text);

// At most `max_chars` bytes of `text` (cut at a UTF-8 boundary), "..." appended when cut: for
// quoting a user's field or line in a message without pasting a whole binary file into it.
std::string Excerpt(std::string_view text, size_t max_chars = 40);

// Base of every lensqc exception. what() is one line meant for the user: the message passes
// through PrintableText, so a quoted field of random bytes can neither break the line nor the
// JSON the error is recorded in.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(PrintableText(message)) {}
};

// The content of a file or an option is invalid: the message names the file and line, or the field.
class InvalidInputError : public Error {
 public:
  using Error::Error;
};

// A file or folder could not be opened, read or written.
class IoError : public Error {
 public:
  using Error::Error;
};

// A numerical method could not run at all (as opposed to running and not converging).
class SolverError : public Error {
 public:
  using Error::Error;
};

// The graphics system (EGL/OpenGL) could not be set up or failed.
class RenderError : public Error {
 public:
  using Error::Error;
};

// "path:line: message", the form compilers use, so editors can jump to it.
std::string AtLine(const std::string& path, long line, const std::string& message);

}  // namespace lensqc
