#include "reports/index_html.h"

#include <cmath>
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

constexpr const char* kStyle = R"css(
body { font-family: sans-serif; margin: 1.5em; color: #222; }
h1 { font-size: 1.4em; margin-bottom: 0.2em; }
p.summary { margin: 0.2em 0; }
table { border-collapse: collapse; margin-top: 1em; }
th, td { border: 1px solid #ccc; padding: 4px 8px; vertical-align: middle; }
th { background: #eee; cursor: pointer; user-select: none; position: sticky; top: 0; }
th.sorted-asc::after { content: " \25B2"; }
th.sorted-desc::after { content: " \25BC"; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.reason { max-width: 28em; font-size: 0.85em; }
img.thumb { width: 160px; height: 160px; display: block; }
tr.pass td.verdict { background: #cfe8d8; }
tr.fail td.verdict { background: #f3c6c6; }
tr.indeterminate td.verdict { background: #f7e0b0; }
tr.error td.verdict, tr.not-run td.verdict { background: #ddd; }
)css";

// Sorts by the clicked column: numerically by data-v where the cells have it, else by text;
// a second click reverses. Rows keep their relative order among equal keys (stable sort).
constexpr const char* kScript = R"js(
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
  h << "<table id=\"lenses\">\n<thead><tr><th>lens</th><th>verdict</th><th>map</th>"
       "<th>RMS (&micro;m)</th><th>PV (&micro;m)</th><th>sphere dev. P95 (D)</th>"
       "<th>cylinder dev. P95 (D)</th><th>outliers</th><th>points</th><th>time (s)</th>"
       "<th>status</th><th>reason</th></tr></thead>\n<tbody>\n";
  for (const IndexRow& r : page.rows) {
    std::string row_class = r.verdict;
    for (char& c : row_class) c = c == ' ' ? '-' : c;
    h << "<tr class=\"" << HtmlEscape(row_class) << "\"><td>";
    if (!r.report_href.empty())
      h << "<a href=\"" << Href(r.report_href) << "\">" << HtmlEscape(r.lens_id) << "</a>";
    else
      h << HtmlEscape(r.lens_id);
    if (!r.result_href.empty()) h << " <a href=\"" << Href(r.result_href) << "\">json</a>";
    h << "</td><td class=\"verdict\">" << HtmlEscape(r.verdict) << "</td><td>";
    if (!r.thumbnail_href.empty())
      h << "<img class=\"thumb\" src=\"" << Href(r.thumbnail_href) << "\" alt=\"deviation map of "
        << HtmlEscape(r.lens_id) << "\">";
    h << "</td>" << Number(r.rms_um, 3) << Number(r.pv_um, 3) << Number(r.mean_sphere_p95_dpt, 3)
      << Number(r.cylinder_p95_dpt, 3) << Number(static_cast<double>(r.outliers), 0)
      << Number(static_cast<double>(r.points_used), 0) << Number(r.seconds, 2) << "<td>"
      << HtmlEscape(r.status) << "</td><td class=\"reason\">" << HtmlEscape(r.reason)
      << "</td></tr>\n";
  }
  h << "</tbody>\n</table>\n<script>" << kScript << "</script>\n</body>\n</html>\n";
  WriteFileAtomically(path, h.str());
}

}  // namespace lensqc::reports
