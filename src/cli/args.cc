#include "cli/args.h"

#include <cmath>
#include <iostream>
#include <sstream>

namespace lensqc::cli {

Args::Args(std::string command, std::string summary)
    : command_(std::move(command)), summary_(std::move(summary)) {
  Flag("help", "show this help and exit");
}

Args& Args::Option(const std::string& name, const std::string& value_name, const std::string& help,
                   const std::string& default_value) {
  specs_[name] = Spec{value_name, help, default_value, false};
  order_.push_back(name);
  return *this;
}

Args& Args::Flag(const std::string& name, const std::string& help) {
  specs_[name] = Spec{"", help, "", true};
  order_.push_back(name);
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
      const auto it = specs_.find(name);
      if (it == specs_.end())
        throw UsageError("unknown option --" + name + " (see lensqc " + command_ + " --help)");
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
          throw UsageError("option --" + name + " needs a value " + it->second.value_name);
        value = argv[++i];
      }
      values_[name] = value;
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
    out << "  --" << name << (s.flag ? "" : " " + s.value_name) << "\n      " << s.help;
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

std::optional<std::string> Args::GetOptional(const std::string& name) const {
  if (auto it = values_.find(name); it != values_.end()) return it->second;
  if (auto it = specs_.find(name); it != specs_.end() && !it->second.default_value.empty())
    return it->second.default_value;
  return std::nullopt;
}

double Args::GetDouble(const std::string& name) const {
  const std::string s = Get(name);
  size_t used = 0;
  double v = 0;
  try {
    v = std::stod(s, &used);
  } catch (...) {
    used = 0;
  }
  if (s.empty() || used != s.size() || !std::isfinite(v))
    throw UsageError("option --" + name + ": '" + s + "' is not a number");
  return v;
}

int Args::GetInt(const std::string& name) const {
  const std::string s = Get(name);
  size_t used = 0;
  int v = 0;
  try {
    v = std::stoi(s, &used);
  } catch (...) {
    used = 0;
  }
  if (s.empty() || used != s.size())
    throw UsageError("option --" + name + ": '" + s + "' is not an integer");
  return v;
}

bool Args::GetFlag(const std::string& name) const { return values_.count(name) > 0; }

}  // namespace lensqc::cli
