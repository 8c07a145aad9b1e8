// Inside the history (not for other modules): what its two stores, SQLite (history.cc) and
// PostgreSQL (history_postgres.cc), share, so both hold the same schema and map a row the same
// way. The History class in history.h is the one interface; it picks a store by the location.
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "qc/plant/history.h"

namespace lensqc::qc::history_internal {

// 1: rows unique on the key (a re-check replaced its row). 2: append-only, with the version.
// 3: the lens-level figures as a JSON object. 4: who and where (station, operator, job,
// generator).
constexpr int kSchemaVersion = 4;

// The columns a row is written with, in this order (the id is the store's).
const std::vector<std::string>& RecordColumnNames();
// A column's value: text, a real (NaN is NULL) or an integer.
using ColumnValue = std::variant<std::string, double, long long>;
std::vector<ColumnValue> RecordColumnValues(const HistoryRecord& record);

// The columns every query selects, in this order: RecordColumnNames() then "id".
std::string SelectedColumns();
// A row from the selected columns, each read by its index in SelectedColumns(): text ("" for
// NULL), real (NaN for NULL), integer.
HistoryRecord RecordFromColumns(const std::function<std::string(int)>& text,
                                const std::function<double(int)>& real,
                                const std::function<long long(int)>& integer);

// What a store does; History serialises the calls (one connection, behind its mutex).
class Store {
 public:
  virtual ~Store() = default;
  virtual long long Record(const HistoryRecord& record) = 0;  // in one transaction
  virtual std::optional<HistoryRecord> Find(const HistoryKey& key) = 0;
  virtual std::optional<HistoryRecord> LatestInFolder(const std::string& output_dir) = 0;
  virtual size_t Count() = 0;
  virtual std::vector<HistoryRecord> All() = 0;
};

// The user information of a database URL: [begin, at) with `at` the '@' that ends it, found as
// libpq looks for it (before the first '/' after the scheme) but ended by the last '@' there,
// not the first (a password may hold an '@'). begin == at == npos when there is none.
struct UserInfo {
  size_t begin = std::string::npos, at = std::string::npos;
  bool Present() const { return at != std::string::npos; }
};
UserInfo FindUserInfo(const std::string& url);
// `url` as libpq must read it: every '@' of the user information but the one ending it written
// "%40" (libpq ends the user information at the first '@' and would take the rest of the
// password for the host, and print it).
std::string UrlForLibpq(const std::string& url);

// A PostgreSQL database by its URL (postgresql://...). Creates the schema on first use (not when
// read-only). Throws IoError with the URL's user information masked.
std::unique_ptr<Store> OpenPostgres(const std::string& url, const HistoryOptions& options);

}  // namespace lensqc::qc::history_internal
