#include "reports/index_html.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <sstream>

#include "core/atomic_file.h"

namespace lensqc::reports {
namespace {

// A figure cell: the text shown and a data-v attribute the sort script compares numerically.
std::string Number(double v, int decimals) {
  std::ostringstream out;
  if (!std::isfinite(v)) {
    out << "<td class=\"num\" data-v=\"\">-</td>";
    return out.str();
  }
  out << "<td class=\"num\" data-v=\"" << std::setprecision(12) << v << "\">" << std::fixed
      << std::setprecision(decimals) << v << "</td>";
  return out.str();
}

// Relative links are made of safe lens ids, but escape them anyway.
std::string Href(const std::string& href) { return HtmlEscape(href); }

// A row's verdict in words: its name, or "not run".
std::string VerdictText(const std::optional<Verdict>& verdict) {
  return verdict ? ToString(*verdict) : "not run";
}

// A verdict as a class name and a filter value: "not run" -> "not-run".
std::string VerdictClass(const std::optional<Verdict>& verdict) {
  std::string c = VerdictText(verdict);
  for (char& ch : c) ch = ch == ' ' ? '-' : ch;
  return c;
}

// A tick value with as many decimals as its step needs (0.5 -> 1 decimal, 0.25 -> 2).
std::string TickText(double v, double step) {
  int decimals = 0;
  while (decimals < 6 &&
         std::abs(step * std::pow(10.0, decimals) - std::round(step * std::pow(10.0, decimals))) >
             1e-6 * std::max(1.0, step * std::pow(10.0, decimals)))
    ++decimals;
  std::ostringstream out;
  out << std::fixed << std::setprecision(decimals) << (std::abs(v) < 1e-12 ? 0.0 : v);
  return out.str();
}

// The palette as a CSS gradient from t = 0 to t = 1 towards `to` ("right", "top").
std::string Gradient(Palette palette, const char* to = "right") {
  constexpr int kStops = 17;
  std::ostringstream out;
  out << "linear-gradient(to " << to;
  for (int i = 0; i < kStops; ++i) {
    const double t = static_cast<double>(i) / (kStops - 1);
    const Rgb c = PaletteColor(palette, t);
    out << ", rgb(" << int(c.r) << "," << int(c.g) << "," << int(c.b) << ") "
        << std::setprecision(4) << 100.0 * t << "%";
  }
  out << ")";
  return out.str();
}

// The page's colour bar: the gradient with its ticks placed along it and the unit.
std::string ScaleBar(const IndexScale& s) {
  std::ostringstream h;
  h << "<div class=\"scale\"><div class=\"bar\" style=\"background: " << Gradient(s.palette)
    << "\"></div><div class=\"ticks\">";
  const ValueRange range{s.min, s.max};
  const std::vector<double> ticks = NiceTicks(range, 6);
  const double step = ticks.size() > 1 ? ticks[1] - ticks[0] : 1.0;
  for (double v : ticks) {
    const double at = s.max > s.min ? 100.0 * (v - s.min) / (s.max - s.min) : 50.0;
    h << "<span style=\"left: " << std::setprecision(4) << at << "%\">"
      << HtmlEscape(TickText(v, step)) << "</span>";
  }
  h << "</div><span class=\"unit\">" << HtmlEscape(s.unit) << "</span></div>\n";
  return h.str();
}

// A thumbnail's own scale beside it: the gradient upwards, its two end values and the unit.
std::string SmallScaleBar(const IndexScale& s) {
  auto value = [](double v) {
    char buffer[32];
    std::snprintf(buffer, sizeof buffer, "%.3g", std::abs(v) < 1e-12 ? 0.0 : v);
    return std::string(buffer);
  };
  std::ostringstream h;
  h << "<div class=\"bar small\" style=\"background: " << Gradient(s.palette, "top")
    << "\"></div><div class=\"ends\"><span>" << HtmlEscape(value(s.max)) << "</span><span>"
    << HtmlEscape(s.unit) << "</span><span>" << HtmlEscape(value(s.min)) << "</span></div>";
  return h.str();
}

// "2026-12-14T09:30:00Z" -> "2026-12-14<br>09:30:00" (the heading says UTC), escaped: the date
// over the time, a narrow column.
std::string CheckedHtml(const std::string& iso) {
  std::string t = iso;
  if (!t.empty() && t.back() == 'Z') t.pop_back();
  if (t.size() > 10 && t[10] == 'T') return HtmlEscape(t.substr(0, 10)) + "<br>" + HtmlEscape(t.substr(11));
  return HtmlEscape(t);
}

// Laid out to fit a 1 400 px screen without sideways scrolling and to show many lenses a screen
// (issue 33.5): small thumbnails with their scale beside them, the reason in small type over a
// wide column, headings that wrap, the check time on two lines.
constexpr const char* kStyle = R"css(
body { font-family: sans-serif; margin: 1em; color: #222; }
h1 { font-size: 1.3em; margin: 0 0 0.2em 0; }
p.summary { margin: 0.1em 0; font-size: 0.9em; }
div.scale { position: relative; width: 360px; margin: 0.5em 0 1.2em 0; }
div.bar { height: 14px; border: 1px solid #888; }
div.ticks { position: relative; height: 1.2em; font-size: 0.8em; }
div.ticks span { position: absolute; top: 2px; transform: translateX(-50%); white-space: nowrap; }
div.scale span.unit { position: absolute; left: 370px; top: 0; font-size: 0.85em; }
div.thumb { display: flex; align-items: stretch; gap: 3px; }
div.bar.small { width: 6px; height: auto; }
div.ends { display: flex; flex-direction: column; justify-content: space-between;
           font-size: 0.7em; line-height: 1; white-space: nowrap; }
div.filter { margin: 0.5em 0; font-size: 0.9em; }
div.filter label { margin-right: 1em; white-space: nowrap; }
table { border-collapse: collapse; margin-top: 0.5em; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 2px 5px; vertical-align: middle; }
th { background: #eee; cursor: pointer; user-select: none; position: sticky; top: 0;
     font-size: 0.9em; }
th.sorted-asc::after { content: " \25B2"; }
th.sorted-desc::after { content: " \25BC"; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.id { white-space: nowrap; }
td.checked { font-size: 0.9em; line-height: 1.15; }
td.reason { min-width: 14em; max-width: 34em; font-size: 0.9em; line-height: 1.2; }
td.reason div + div { margin-top: 0.1em; }
img.thumb { width: 52px; height: 52px; display: block; }
tr.pass td.verdict { background: #cfe8d8; }
tr.fail td.verdict { background: #f3c6c6; }
tr.indeterminate td.verdict { background: #f7e0b0; }
tr.error td.verdict, tr.not-run td.verdict { background: #ddd; }
)css";

// Sorts by the clicked column: numerically by data-v where the cells have it, else by text;
// a second click reverses. Rows keep their relative order among equal keys (stable sort).
constexpr const char* kSortScript = R"js(
(function () {
  var table = document.getElementById('lenses');
  var headers = table.tHead.rows[0].cells;
  Array.prototype.forEach.call(headers, function (th, column) {
    th.addEventListener('click', function () {
      var asc = !th.classList.contains('sorted-asc');
      Array.prototype.forEach.call(headers, function (h) {
        h.classList.remove('sorted-asc', 'sorted-desc');
      });
      th.classList.add(asc ? 'sorted-asc' : 'sorted-desc');
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      var key = function (row) {
        var cell = row.cells[column];
        if (cell.hasAttribute('data-v')) {
          var v = cell.getAttribute('data-v');
          return v === '' ? Infinity : parseFloat(v);
        }
        return cell.textContent.trim().toLowerCase();
      };
      rows.map(function (row, i) { return [key(row), i, row]; })
          .sort(function (a, b) {
            if (a[0] < b[0]) return asc ? -1 : 1;
            if (a[0] > b[0]) return asc ? 1 : -1;
            return a[1] - b[1];
          })
          .forEach(function (entry) { body.appendChild(entry[2]); });
    });
  });
})();
)js";

// Shows the rows whose verdict is ticked and whose lens id contains the typed text (ignoring
// case). The filter starts from the address's fragment (#verdict=fail,error&id=B7; no verdict
// part: every verdict) and is written back there as it changes.
constexpr const char* kFilterScript = R"js(
(function () {
  var rows = document.getElementById('lenses').tBodies[0].rows;
  var boxes = document.querySelectorAll('#filter input[name=verdict]');
  var text = document.getElementById('id-filter');
  var shown = document.getElementById('shown');
  var params = {};
  location.hash.replace(/^#/, '').split('&').forEach(function (part) {
    var eq = part.indexOf('=');
    if (eq > 0) params[part.slice(0, eq)] = decodeURIComponent(part.slice(eq + 1));
  });
  if ('verdict' in params) {
    var wanted = params.verdict.split(',');
    Array.prototype.forEach.call(boxes, function (b) {
      b.checked = wanted.indexOf(b.value) >= 0;
    });
  }
  if ('id' in params) text.value = params.id;
  function apply(remember) {
    var on = {}, ticked = [];
    Array.prototype.forEach.call(boxes, function (b) {
      on[b.value] = b.checked;
      if (b.checked) ticked.push(b.value);
    });
    var needle = text.value.trim().toLowerCase();
    var n = 0;
    Array.prototype.forEach.call(rows, function (row) {
      var id = row.getAttribute('data-id').toLowerCase();
      var show = on[row.className] !== false && id.indexOf(needle) >= 0;
      row.hidden = !show;
      if (show) ++n;
    });
    shown.textContent = n + ' of ' + rows.length + ' lenses shown';
    if (!remember) return;
    var hash = ticked.length === boxes.length ? '' : 'verdict=' + ticked.join(',');
    if (needle) hash += (hash ? '&' : '') + 'id=' + encodeURIComponent(text.value.trim());
    try {
      history.replaceState(null, '', hash ? '#' + hash : location.pathname);
    } catch (e) {
      // A browser that refuses it for file:// pages keeps the filter without the address.
    }
  }
  Array.prototype.forEach.call(boxes, function (b) {
    b.addEventListener('change', function () { apply(true); });
  });
  text.addEventListener('input', function () { apply(true); });
  apply(false);
})();
)js";

// The filter bar: a box per verdict the rows have (with its count) and the id text field.
std::string FilterBar(const std::vector<IndexRow>& rows) {
  const std::optional<Verdict> order[] = {Verdict::kPass, Verdict::kFail, Verdict::kIndeterminate,
                                          Verdict::kError, std::nullopt};
  std::ostringstream h;
  h << "<div class=\"filter\" id=\"filter\">show ";
  for (const std::optional<Verdict>& v : order) {
    const auto n = std::count_if(rows.begin(), rows.end(),
                                 [&](const IndexRow& r) { return r.verdict == v; });
    if (n == 0) continue;
    h << "<label><input type=\"checkbox\" name=\"verdict\" value=\""
      << HtmlEscape(VerdictClass(v)) << "\" checked> " << VerdictText(v) << " (" << n
      << ")</label>";
  }
  h << "<label>lens id contains <input type=\"search\" id=\"id-filter\" size=\"12\" "
       "autocomplete=\"off\"></label> <span id=\"shown\"></span></div>\n";
  return h.str();
}

void WriteRow(std::ostringstream& h, const IndexRow& r, const std::vector<IndexColumn>& columns) {
  h << "<tr class=\"" << HtmlEscape(VerdictClass(r.verdict)) << "\" data-id=\""
    << HtmlEscape(r.lens_id) << "\"><td class=\"id\">";
  if (!r.report_href.empty())
    h << "<a href=\"" << Href(r.report_href) << "\">" << HtmlEscape(r.lens_id) << "</a>";
  else
    h << HtmlEscape(r.lens_id);
  if (!r.result_href.empty()) h << " <a href=\"" << Href(r.result_href) << "\">json</a>";
  h << "</td><td class=\"verdict\">" << HtmlEscape(VerdictText(r.verdict)) << "</td><td class=\"reason\">";
  for (const std::string& line : r.reason_lines) h << "<div>" << HtmlEscape(line) << "</div>";
  h << "</td><td>";
  if (!r.thumbnail_href.empty()) {
    h << "<div class=\"thumb\"><img class=\"thumb\" src=\"" << Href(r.thumbnail_href)
      << "\" alt=\"deviation map of " << HtmlEscape(r.lens_id) << "\">";
    if (r.thumbnail_scale) h << SmallScaleBar(*r.thumbnail_scale);
    h << "</div>";
  }
  h << "</td><td class=\"checked\">" << CheckedHtml(r.checked_utc) << "</td>";
  for (size_t i = 0; i < columns.size(); ++i)
    h << Number(i < r.figures.size() ? r.figures[i] : std::nan(""), columns[i].decimals);
  h << "<td>" << HtmlEscape(r.status) << "</td></tr>\n";
}

}  // namespace

std::string HtmlEscape(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&#39;"; break;
      default: out += c;
    }
  }
  return out;
}

void WriteIndexHtml(const IndexPage& page, const std::filesystem::path& path) {
  std::ostringstream h;
  h << "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>"
    << HtmlEscape(page.title) << "</title>\n<style>" << kStyle << "</style>\n</head>\n<body>\n<h1>"
    << HtmlEscape(page.title) << "</h1>\n";
  for (const std::string& line : page.summary_lines)
    h << "<p class=\"summary\">" << HtmlEscape(line) << "</p>\n";
  if (!page.scale_caption.empty())
    h << "<p class=\"summary\">" << HtmlEscape(page.scale_caption) << "</p>\n";
  if (page.scale) h << ScaleBar(*page.scale);
  h << FilterBar(page.rows);
  h << "<table id=\"lenses\">\n<thead><tr><th>lens</th><th>verdict</th><th>reason</th>"
       "<th>map</th><th>checked (UTC)</th>";
  for (const IndexColumn& c : page.figure_columns) h << "<th>" << HtmlEscape(c.heading) << "</th>";
  h << "<th>status</th></tr></thead>\n<tbody>\n";
  for (const IndexRow& r : page.rows) WriteRow(h, r, page.figure_columns);
  h << "</tbody>\n</table>\n<script>" << kSortScript << kFilterScript
    << "</script>\n</body>\n</html>\n";
  WriteFileAtomically(path, h.str());
}

}  // namespace lensqc::reports
