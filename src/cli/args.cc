#include "cli/args.h"

#include <cmath>
#include <iostream>
#include <sstream>

#include "qc/check/options.h"

namespace lensqc::cli {

Args::Args(std::string command, std::string summary)
    : command_(std::move(command)), summary_(std::move(summary)) {
  Flag("help", "show this help and exit");
}

Args& Args::Option(const std::string& name, const std::string& value_name, const std::string& help,
                   const std::string& default_value) {
  specs_[name] = Spec{value_name, help, default_value, false, {}};
  order_.push_back(name);
  return *this;
}

Args& Args::Flag(const std::string& name, const std::string& help) {
  specs_[name] = Spec{"", help, "", true, {}};
  order_.push_back(name);
  return *this;
}

Args& Args::RepeatedOption(const std::string& name, const std::string& value_name,
                           const std::string& help) {
  Option(name, value_name, help + " (may be given several times)");
  specs_[name].repeated = true;
  return *this;
}

Args& Args::Alias(const std::string& alias, const std::string& name) {
  alias_of_[alias] = name;
  specs_.at(name).aliases.push_back(alias);
  return *this;
}

Args& Args::Positional(const std::string& name, const std::string& help, bool required) {
  positional_specs_.push_back({name, help, required});
  return *this;
}

bool Args::Parse(const std::vector<std::string>& argv) {
  size_t next_positional = 0;
  for (size_t i = 0; i < argv.size(); ++i) {
    const std::string& a = argv[i];
    if (a.rfind("--", 0) == 0 && a.size() > 2) {
      std::string name = a.substr(2), value;
      bool inline_value = false;
      if (const auto eq = name.find('='); eq != std::string::npos) {
        value = name.substr(eq + 1);
        name = name.substr(0, eq);
        inline_value = true;
      }
      const std::string typed = name;
      if (const auto alias = alias_of_.find(name); alias != alias_of_.end()) name = alias->second;
      const auto it = specs_.find(name);
      if (it == specs_.end())
        throw UsageError("unknown option --" + typed + " (see lensqc " + command_ + " --help)");
      // A repeated option is a mistake (an edited command line, a pasted default): which value
      // counts must not depend on the order.
      if (const auto before = typed_.find(name); before != typed_.end() && !it->second.repeated)
        throw UsageError(before->second == "--" + typed
                             ? "option --" + typed + " given twice"
                             : "options " + before->second + " and --" + typed +
                                   " are the same option, given twice");
      typed_[name] = "--" + typed;
      if (it->second.flag) {
        if (inline_value) throw UsageError("option --" + name + " takes no value");
        values_[name] = "1";
        if (name == "help") {
          std::cout << Help();
          return false;
        }
        continue;
      }
      if (!inline_value) {
        if (i + 1 >= argv.size())
          throw UsageError("option --" + typed + " needs a value " + it->second.value_name);
        value = argv[++i];
      }
      values_[name] = value;
      repeated_values_[name].push_back(value);
    } else {
      if (next_positional >= positional_specs_.size())
        throw UsageError("unexpected argument '" + a + "' (see lensqc " + command_ + " --help)");
      values_[positional_specs_[next_positional++].name] = a;
    }
  }
  for (size_t p = next_positional; p < positional_specs_.size(); ++p)
    if (positional_specs_[p].required)
      throw UsageError("missing argument " + positional_specs_[p].name + " (see lensqc " +
                       command_ + " --help)");
  return true;
}

std::string Args::Help() const {
  std::ostringstream out;
  out << "usage: lensqc " << command_ << " [options]";
  for (const auto& p : positional_specs_) out << (p.required ? " " : " [") << p.name << (p.required ? "" : "]");
  out << "\n\n" << summary_ << "\n";
  if (!positional_specs_.empty()) {
    out << "\narguments:\n";
    for (const auto& p : positional_specs_) out << "  " << p.name << "\n      " << p.help << "\n";
  }
  out << "\noptions:\n";
  for (const std::string& name : order_) {
    const Spec& s = specs_.at(name);
    out << "  --" << name << (s.flag ? "" : " " + s.value_name);
    for (const std::string& a : s.aliases) out << ", --" << a;
    out << "\n      " << s.help;
    if (!s.default_value.empty()) out << " (default " << s.default_value << ")";
    out << "\n";
  }
  return out.str();
}

bool Args::Has(const std::string& name) const { return values_.count(name) > 0; }

std::string Args::Get(const std::string& name) const {
  if (auto v = GetOptional(name)) return *v;
  return "";
}

std::vector<std::string> Args::GetAll(const std::string& name) const {
  const auto it = repeated_values_.find(name);
  return it == repeated_values_.end() ? std::vector<std::string>{} : it->second;
}

std::optional<std::string> Args::GetOptional(const std::string& name) const {
  if (auto it = values_.find(name); it != values_.end()) return it->second;
  if (auto it = specs_.find(name); it != specs_.end() && !it->second.default_value.empty())
    return it->second.default_value;
  return std::nullopt;
}

double Args::GetDouble(const std::string& name) const {
  const std::string s = Get(name);
  const std::optional<double> v = qc::ParseDecimal(s);
  if (!v) throw UsageError(Typed(name) + ": '" + s + "' is not a decimal number");
  return *v;
}

int Args::GetInt(const std::string& name) const {
  const std::string s = Get(name);
  const std::optional<int> v = qc::ParseDecimalInt(s);
  if (!v) throw UsageError(Typed(name) + ": '" + s + "' is not an integer");
  return *v;
}

std::string Args::Typed(const std::string& name) const {
  const auto it = typed_.find(name);
  return it == typed_.end() ? "--" + name : it->second;
}

bool Args::GetFlag(const std::string& name) const { return values_.count(name) > 0; }

}  // namespace lensqc::cli
