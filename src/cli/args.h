// A small, strict command-line parser: every option is declared with its help text; anything
// undeclared, given twice (also under an old name) or of the wrong form is an error (exit code 2),
// so a typo or a pasted-over command line never silently changes a QC result.
#pragma once

#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace lensqc::cli {

// Thrown for an unknown option, a missing value or a value of the wrong form.
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Args {
 public:
  Args(std::string command, std::string summary);

  // Declares "--name VALUE" (value_name non-empty) or a flag "--name" (value_name empty).
  Args& Option(const std::string& name, const std::string& value_name, const std::string& help,
               const std::string& default_value = "");
  Args& Flag(const std::string& name, const std::string& help);
  // Declares "--name VALUE" that may be given several times (every value counts, in order).
  Args& RepeatedOption(const std::string& name, const std::string& value_name,
                       const std::string& help);
  // Accepts "--alias" for the declared option `name` (an old name kept working); shown in help.
  Args& Alias(const std::string& alias, const std::string& name);
  // Declares a positional argument (in order).
  Args& Positional(const std::string& name, const std::string& help, bool required = true);

  // Parses argv (without the command itself). Returns false if --help was given (help printed).
  bool Parse(const std::vector<std::string>& argv);
  std::string Help() const;

  bool Has(const std::string& name) const;
  std::string Get(const std::string& name) const;  // value or default; "" if neither
  std::optional<std::string> GetOptional(const std::string& name) const;
  // Decimal numbers only (no hex, inf or nan; see qc::ParseDecimal); throw UsageError naming
  // the option as typed.
  double GetDouble(const std::string& name) const;
  int GetInt(const std::string& name) const;
  // "--name" as the user typed it (an alias where one was used); "--name" if not given.
  std::string Typed(const std::string& name) const;
  bool GetFlag(const std::string& name) const;
  // Every value of a RepeatedOption, in the order given; empty if none.
  std::vector<std::string> GetAll(const std::string& name) const;

 private:
  struct Spec {
    std::string value_name, help, default_value;
    bool flag = false;
    std::vector<std::string> aliases;
    bool repeated = false;
  };
  struct PositionalSpec {
    std::string name, help;
    bool required = true;
  };
  std::string command_, summary_;
  std::vector<std::string> order_;
  std::map<std::string, Spec> specs_;
  std::vector<PositionalSpec> positional_specs_;
  std::map<std::string, std::string> values_;
  std::map<std::string, std::vector<std::string>> repeated_values_;
  std::map<std::string, std::string> alias_of_;  // alias -> declared name
  std::map<std::string, std::string> typed_;     // declared name -> spelling used

};

}  // namespace lensqc::cli
