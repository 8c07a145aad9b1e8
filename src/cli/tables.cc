// lensqc tables: the reference tables of the documentation (every check option, the tolerance
// file's keys, the manifest's columns), printed from the tables the program itself reads, so the
// docs cannot drift from them: scripts/gen-docs.sh writes this output into docs/, and CTest
// docs_tables_current fails when a docs block differs from it.
#include <algorithm>
#include <iostream>
#include <sstream>

#include "cli/commands.h"
#include "core/errors.h"
#include "core/log.h"
#include "qc/check/figures.h"
#include "qc/check/options.h"
#include "qc/plant/batch.h"

namespace lensqc::cli {
namespace {

// A table to print: a header and rows of plain-text cells. A code column's cell is a
// comma-separated list of names (flags, keys), each set as code in Markdown.
struct Table {
  std::vector<std::string> header;
  std::vector<bool> code;  // per column
  std::vector<std::vector<std::string>> rows;
};

// One printable table; a new table is one more entry in kTables.
struct TableEntry {
  const char* name;
  const char* summary;
  Table (*make)();
};

std::string Join(const std::vector<std::string>& items) {
  std::string out;
  for (const std::string& i : items) out += (out.empty() ? "" : ", ") + i;
  return out;
}

std::string Snake(std::string_view s) {
  std::string out(s);
  std::replace(out.begin(), out.end(), '-', '_');
  return out;
}

// Where a row is offered besides an --options file (which takes every option).
std::string Places(const qc::OptionSpec& s) {
  std::vector<std::string> places;
  if (s.places & qc::kCommandLine) places.push_back("command line");
  if (s.places & qc::kManifest) places.push_back("manifest");
  if (s.places & qc::kToleranceFile) places.push_back("tolerance file");
  places.push_back("--options");
  return Join(places);
}

// The default as the command line would write it; "" (an empty text or list) reads "none".
std::string DefaultText(const qc::OptionSpec& s) {
  static const qc::CheckOptions defaults;
  const std::string text = qc::OptionToText(defaults, s);
  return text.empty() ? "none" : text;
}

std::string UnitText(const qc::OptionSpec& s) { return s.unit.empty() ? "" : std::string(s.unit); }

Table OptionsTable() {
  Table t{{"option", "flag", "unit", "allowed values", "default", "offered in", "meaning"},
          {true, true, false, false, false, false, false},
          {}};
  for (const qc::OptionSpec& s : qc::CheckOptionTable()) {
    std::vector<std::string> flags;
    if (s.places & qc::kCommandLine) {
      flags.push_back(s.Flag());
      for (const std::string& a : s.AliasFlags()) flags.push_back(a);
    }
    t.rows.push_back({std::string(s.name), Join(flags), UnitText(s), qc::OptionRule(s),
                      DefaultText(s), Places(s), std::string(s.doc)});
  }
  return t;
}

Table TolerancesTable() {
  Table t{{"key", "old names", "unit", "allowed values", "default", "meaning"},
          {true, true, false, false, false, false},
          {}};
  for (const qc::OptionSpec& s : qc::CheckOptionTable()) {
    if (!(s.places & qc::kToleranceFile)) continue;
    std::vector<std::string> old;
    for (std::string_view a : s.aliases) old.push_back(Snake(a));
    t.rows.push_back({std::string(s.name), Join(old), UnitText(s), qc::OptionJsonRule(s),
                      DefaultText(s), std::string(s.doc)});
  }
  return t;
}

Table ManifestTable() {
  Table t{{"column", "old names", "unit", "allowed values", "default", "meaning"},
          {true, true, false, false, false, false},
          {}};
  for (const qc::ManifestFileColumn& c : qc::ManifestFileColumns())
    t.rows.push_back({std::string(c.name), "", "", std::string(c.rule), "required",
                      std::string(c.doc)});
  for (const qc::OptionSpec& s : qc::CheckOptionTable()) {
    if (!(s.places & qc::kManifest)) continue;
    std::vector<std::string> old;
    for (std::string_view a : s.aliases) old.push_back(Snake(a));
    t.rows.push_back({std::string(s.name), Join(old), UnitText(s), qc::OptionRule(s),
                      DefaultText(s), std::string(s.doc)});
  }
  return t;
}

Table FiguresTable() {
  Table t{{"name", "unit", "meaning", "offered in"}, {true, false, false, false}, {}};
  for (const qc::FigureSpec& f : qc::ResultFigureTable()) {
    std::string meaning(f.meaning);
    if (f.family) meaning += Str("; for ", f.family->meaning);
    t.rows.push_back({std::string(f.name), f.unit.empty() ? "count" : std::string(f.unit),
                      meaning, qc::FigureOfferedText(f)});
  }
  return t;
}

const TableEntry kTables[] = {
    {"options", "every check option: flag, manifest column, tolerance-file key, --options key",
     OptionsTable},
    {"tolerances", "the keys of a --tolerances file", TolerancesTable},
    {"manifest", "the columns of a batch manifest", ManifestTable},
    {"figures", "every result figure: history columns, summaries, index, trend, watch line",
     FiguresTable},
};

// A Markdown cell: '|' would end the cell and '<' may open HTML, so both are escaped; a code
// cell's names are each set as code.
std::string MarkdownCell(const std::string& text, bool code) {
  if (text.empty()) return "";
  if (code) {
    std::string out, item;
    std::istringstream in(text);
    while (std::getline(in, item, ',')) {
      const size_t start = item.find_first_not_of(' ');
      out += (out.empty() ? "`" : ", `") + item.substr(start) + "`";
    }
    return out;
  }
  std::string out;
  for (char c : text) {
    if (c == '|') out += "\\|";
    else if (c == '<') out += "&lt;";
    else out += c;
  }
  return out;
}

void PrintMarkdown(const Table& t, std::ostream& out) {
  auto row = [&](const std::vector<std::string>& cells, bool header) {
    out << "|";
    for (size_t i = 0; i < cells.size(); ++i)
      out << " " << (header ? cells[i] : MarkdownCell(cells[i], t.code[i])) << " |";
    out << "\n";
  };
  row(t.header, true);
  out << "|";
  for (size_t i = 0; i < t.header.size(); ++i) out << "---|";
  out << "\n";
  for (const std::vector<std::string>& r : t.rows) row(r, false);
}

// Characters, not bytes, of UTF-8 text ("µm" is two), so that columns line up on a terminal.
size_t TextWidth(const std::string& text) {
  size_t n = 0;
  for (unsigned char c : text) n += (c & 0xc0) != 0x80;
  return n;
}

// Plain text for a terminal: every column but the last padded to its widest cell.
void PrintText(const Table& t, std::ostream& out) {
  std::vector<size_t> width(t.header.size(), 0);
  for (size_t i = 0; i < t.header.size(); ++i) {
    width[i] = TextWidth(t.header[i]);
    for (const std::vector<std::string>& r : t.rows) width[i] = std::max(width[i], TextWidth(r[i]));
  }
  auto row = [&](const std::vector<std::string>& cells) {
    for (size_t i = 0; i < cells.size(); ++i) {
      out << cells[i];
      if (i + 1 < cells.size()) out << std::string(width[i] - TextWidth(cells[i]) + 2, ' ');
    }
    out << "\n";
  };
  row(t.header);
  for (const std::vector<std::string>& r : t.rows) row(r);
}

std::string TableNames() {
  std::string names;
  for (const TableEntry& e : kTables) names += (names.empty() ? "" : ", ") + std::string(e.name);
  return names;
}

}  // namespace

int RunTables(const std::vector<std::string>& argv) {
  std::string summary =
      "Prints a reference table from the tables lensqc reads, as the docs list it:";
  for (const TableEntry& e : kTables) summary += Str("\n  ", e.name, ": ", e.summary);
  summary += "\nscripts/gen-docs.sh writes them into docs/ with --markdown.";
  Args args("tables", summary);
  args.Positional("NAME", "the table: " + TableNames());
  args.Flag("markdown", "print a Markdown table (default: aligned plain text)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  const std::string name = args.Get("NAME");
  for (const TableEntry& e : kTables) {
    if (name != e.name) continue;
    const Table t = e.make();
    if (args.GetFlag("markdown"))
      PrintMarkdown(t, std::cout);
    else
      PrintText(t, std::cout);
    return kExitOk;
  }
  throw UsageError(Str("unknown table '", Excerpt(name), "' (known: ", TableNames(), ")"));
}

}  // namespace lensqc::cli
