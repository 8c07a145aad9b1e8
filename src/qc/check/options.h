// The check options, each described once: the table below drives validation, the command-line
// flags of `check` and `batch` (and their help), the manifest columns, the tolerance-file keys,
// result.json "options" (JSON out), reading options back from such JSON (JSON in) and the history
// key. Nothing else lists the options, so the entry points cannot drift apart.
//
// Adding an option (one row, nothing else):
//   1. Add the field to CheckOptions (check.h) with its default and a comment.
//   2. Add a row to its group in options.cc (LensRows, ToleranceRows, AnalysisRows,
//      RegistrationRows; the groups and their rows are in help order):
//        {"coverage_fraction", {}, "", "F", Field(coverage_fraction), Closed(0, 1), "",
//         kCommandLine | kManifest, "least share of the clear aperture the points must cover"},
//      i.e. canonical name (snake_case with its unit suffix: _mm, _um, _dpt, _deg; it is the JSON
//      key, the manifest column and the tolerance-file key, and its kebab-case form with "--" is
//      the flag), old names still accepted (kebab-case, as the flag was spelt), unit for messages
//      and help, value name for help, the field, the allowed range, the word that means "unset"
//      ("off" for a tolerance, "auto" for an estimated value, "" for none), where the option is
//      offered, and one line of help. Field() takes the member path inside CheckOptions
//      (e.g. Field(tolerances.pv_um)); bool, int, std::optional<int>, double, lists of double or
//      int, std::string and std::filesystem::path fields (text as given; a range does not apply)
//      work as they are; an enum needs an OptionChoice instead of Field() (see "units"). A
//      free-text field (a name, see "station") also gives max_text_chars after the help.
//   3. Nothing more: the round-trip test (tests/qc/options_test.cc) sets every row through each
//      of its entry points from the table itself; add the row to kTestValues there only if the
//      generic non-default value (TestValue) is not valid for it.
#pragma once

#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "qc/check/check.h"

namespace lensqc::qc {

// Where an option is offered besides JSON in and out (every option is in those).
enum OptionPlace : unsigned {
  kCommandLine = 1u,    // a flag of `check` and `batch`
  kManifest = 2u,       // a column of a batch manifest (a per-lens override)
  kToleranceFile = 4u,  // a key of the tolerance file
};

// Allowed values of a number (of every element of a list); bounds may be open or infinite.
struct OptionRange {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  bool min_open = false, max_open = false;
};
inline OptionRange Closed(double lo, double hi) { return {lo, hi, false, false}; }
inline OptionRange AtLeast(double lo) {
  return {lo, std::numeric_limits<double>::infinity(), false, false};
}
inline OptionRange Above(double lo) {
  return {lo, std::numeric_limits<double>::infinity(), true, false};
}
inline OptionRange Open(double lo, double hi) { return {lo, hi, true, true}; }
inline OptionRange LeftOpen(double lo, double hi) { return {lo, hi, true, false}; }
inline OptionRange RightOpen(double lo, double hi) { return {lo, hi, false, true}; }

// An enum field, reached through its names.
struct OptionChoice {
  std::vector<std::string_view> names;                  // accepted values, the first the default
  std::string (*get)(const CheckOptions&);              // current value's name
  void (*set)(CheckOptions&, const std::string& name);  // name is one of `names`
};

// How a row reaches its field: a function returning a reference to it, or an enum's names.
using OptionField = std::variant<double& (*)(CheckOptions&),
                                 int& (*)(CheckOptions&),
                                 std::optional<int>& (*)(CheckOptions&),
                                 bool& (*)(CheckOptions&),
                                 std::vector<double>& (*)(CheckOptions&),
                                 std::vector<int>& (*)(CheckOptions&),
                                 std::string& (*)(CheckOptions&),
                                 std::filesystem::path& (*)(CheckOptions&),
                                 OptionChoice>;

struct OptionSpec {
  std::string_view name;                  // canonical: JSON key, manifest column, tolerance key
  std::vector<std::string_view> aliases;  // old flag names (kebab-case), still accepted
  std::string_view unit;                  // "um", "mm", "D", "deg", ... or "" (a pure number)
  std::string_view value_name;            // for the help: "L", "MM", "N"
  OptionField field;
  OptionRange range;            // of the number (every element of a list)
  std::string_view unset_word;  // "off": a tolerance (NaN disables it); "auto": NaN estimates
  unsigned places = 0;          // OptionPlace bits
  std::string_view doc;         // one line of help
  // A text field with a limit is free text: at most this many characters (UTF-8), none of them
  // a control character. 0: text as given (paths, lists).
  size_t max_text_chars = 0;

  bool IsTolerance() const { return unset_word == "off"; }
  bool IsFlag() const { return std::holds_alternative<bool& (*)(CheckOptions&)>(field); }
  // "--pv-um"; a bool whose default is true is switched off by "--no-<name>".
  std::string Flag() const;
  // "--index" for the alias "index".
  std::vector<std::string> AliasFlags() const;
};

// Every option of a check, in help order.
const std::vector<OptionSpec>& CheckOptionTable();

// The row named `name`: the canonical name, a flag without "--" (kebab-case) or an alias in
// either spelling; null if none.
const OptionSpec* FindOption(std::string_view name);

// Strict decimal numbers: an optional sign, digits with an optional '.', an optional exponent
// ("e-3"). No hex ("0x10", "0x1p-2"), no "inf" or "nan", no blanks or trailing characters;
// nullopt for those and for values beyond double (or int) range.
std::optional<double> ParseDecimal(std::string_view text);
std::optional<int> ParseDecimalInt(std::string_view text);

// Sets the option from text as typed on the command line or in a manifest cell: a decimal number,
// a comma-separated list of them, a choice's name, "true"/"false" for a bool, or the unset word.
// The value is checked against the range. Throws InvalidInputError starting with `label` (how the
// user named it: "--pv-um", "m.csv:3: column pv_um"): "<label>: '0x10' is not a decimal number",
// "<label> must be > 0 um or 'off', got -1".
void SetOptionFromText(CheckOptions& options,
                       const OptionSpec& spec,
                       std::string_view text,
                       const std::string& label);
// The same from a JSON value (null is the unset word; a bool for a flag). Throws as above.
void SetOptionFromJson(CheckOptions& options,
                       const OptionSpec& spec,
                       const nlohmann::json& value,
                       const std::string& label);
// The option's value as JSON (NaN and an unset face as null).
nlohmann::json OptionToJson(const CheckOptions& options, const OptionSpec& spec);
// The option's value as the text SetOptionFromText reads (for help defaults).
std::string OptionToText(const CheckOptions& options, const OptionSpec& spec);
// The allowed values in words: "> 0 um or 'off'", "in [1, 3]", "um, mm or m".
std::string OptionRule(const OptionSpec& spec);
// The same as a JSON file (a tolerance file, --options) must follow it: "> 0 um or null (off)".
std::string OptionJsonRule(const OptionSpec& spec);

// Checks every option against its row; messages name the flag ("--pv-um must be > 0 um or 'off',
// got -1"), or the canonical name where an option has no flag.
void ValidateOptionTable(const CheckOptions& options);

// result.json "options": {"design", "measured", "lens_id", then every row by canonical name}.
nlohmann::json CheckOptionsToJson(const CheckOptions& options);
// Reads such an object over `base`: known keys set their option (checked), "design", "measured"
// and "lens_id" the inputs; an unknown key is an error. `source` names the origin in messages
// ("run/result.json"). Throws InvalidInputError.
CheckOptions CheckOptionsFromJson(const nlohmann::json& object,
                                  const CheckOptions& base,
                                  const std::string& source);

// Reads a tolerance file (JSON object; keys: the options offered there, by canonical name or
// alias; null unsets) into `options`. Throws IoError / InvalidInputError naming the file and key.
void ApplyToleranceFile(const std::filesystem::path& path, CheckOptions& options);

// Reads an options file over `base`: a JSON object as CheckOptionsToJson writes, or a result.json
// (its "options" object is used). Throws IoError / InvalidInputError naming the file and key.
CheckOptions ReadOptionsFile(const std::filesystem::path& path, const CheckOptions& base);

}  // namespace lensqc::qc
