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
// generator). 5: the design's geometry hash (lenses grouped by the design they are, issue 33.3).
// 6: tamper evidence (issue 32): the SHA-256 of the lens's output files, and each row's hash of
// its own content chained to the previous row's (rows of older schemas chained at migration).
constexpr int kSchemaVersion = 6;

// A column's type, mapped per back end (ColumnDefinition).
enum class ColumnType { kText, kReal, kInteger };
enum class Backend { kSqlite, kPostgres };

// A column's value: text, a real (NaN is NULL) or an integer.
using ColumnValue = std::variant<std::string, double, long long>;

// A row as a store read it, each column by its name: text ("" for NULL), real (NaN for NULL),
// integer (0 for NULL).
struct ColumnReader {
  std::function<std::string(const std::string&)> text;
  std::function<double(const std::string&)> real;
  std::function<long long(const std::string&)> integer;
};

// One column of the table `checks` (the id aside, which is the store's).
struct Column {
  std::string name;
  ColumnType type = ColumnType::kText;
  std::string constraint;  // "NOT NULL", "NOT NULL DEFAULT ''", "" (NULL allowed)
  int since_version = 1;   // the schema version that added it (migrations add it in place)
  std::function<ColumnValue(const HistoryRecord&)> get;
  std::function<void(HistoryRecord&, const ColumnReader&)> set;
};

// Every column in schema order: the record's own (key, times, paths, options, verdict, reason),
// the history-column figures of the figures table (qc/check/figures.h), then the rest.
const std::vector<Column>& HistoryColumns();
// "name TYPE constraint" in the back end's types (SQLite REAL / PostgreSQL DOUBLE PRECISION).
std::string ColumnDefinition(const Column& column, Backend backend);
// The table's column definitions, the id first: the body of CREATE TABLE checks (...), the one
// schema of both back ends.
std::string TableDefinition(Backend backend);
// The statements that bring a table of schema `from_version` (2 or later: it lacks only columns)
// to this one: "ALTER TABLE checks ADD COLUMN ...;" for each column added since, with its default
// (PostgreSQL: IF NOT EXISTS); "" when none is missing.
std::string AddedColumnsSql(int from_version, Backend backend);
// The indexes on the key (a batch's skip test) and on the folder (SQL common to both).
extern const char* const kIndexes;

// The columns every query selects: every column then "id", comma-separated.
std::string SelectedColumns();
// A record from a row read by column name.
HistoryRecord RecordFromColumns(const ColumnReader& row);

// Text as both stores keep it: valid UTF-8 without NUL as it is, anything else escaped ("\xNN")
// the same way every time (PostgreSQL stores no other text), so that a folder written and looked
// up again still matches and a row hashes the same in both.
std::string StorableText(const std::string& s);
// The shortest text that reads back as exactly `v` ("0" for either zero).
std::string ExactNumber(double v);

// A row's values as stored, one per HistoryColumns() entry (text StorableText, a real that is not
// finite NaN: NULL). What the chain hashes: the same whether made from a record before its insert
// or read back from either store.
using StoredRow = std::vector<ColumnValue>;
StoredRow StoredRowOf(const HistoryRecord& record);
StoredRow StoredRowOf(const ColumnReader& row);
// The position of the column `name` in HistoryColumns() (throws IoError for an unknown name).
size_t ColumnIndex(const std::string& name);
// `row` as the chain's link number `id` after the link whose hash is `prev_sha256`: its
// chain_schema, prev_sha256 and row_sha256 set (the hash of RowContent).
void ChainRow(long long id, const std::string& prev_sha256, StoredRow& row);
// The canonical text a row's hash is the SHA-256 of: the id and every column the row's
// chain_schema had (its own hash aside), by name, as JSON with sorted keys.
std::string RowContent(long long id, const StoredRow& row);
// The chain walked over `rows` (in id order): the first row changed, deleted before or inserted
// out of order, or how many verified.
ChainVerification VerifyRows(const std::vector<std::pair<long long, StoredRow>>& rows);

// The table of the dispositions (CREATE TABLE IF NOT EXISTS, with its index), in the back end's
// types; the columns every query of it selects; one read by column name; its values in that
// order (the id aside); and the canonical text its hash is the SHA-256 of.
std::string DispositionsTableSql(Backend backend);
extern const char* const kDispositionColumns;  // "check_id, check_sha256, ..., row_sha256"
Disposition DispositionFromColumns(const ColumnReader& row);
std::vector<ColumnValue> DispositionValues(const Disposition& d);
std::string DispositionContent(const Disposition& d);
// The disposition's chain fields set for id `id` after the disposition whose hash is `prev`.
void ChainDisposition(long long id, const std::string& prev, Disposition& d);

// What a store does; History serialises the calls (one connection, behind its mutex).
class Store {
 public:
  virtual ~Store() = default;
  // In one transaction, serialised with every other writer: the row chained to the latest one.
  virtual long long Record(const HistoryRecord& record) = 0;
  // Every row as stored, in id order.
  virtual std::vector<std::pair<long long, StoredRow>> StoredRows() = 0;
  // In one transaction, under the same lock as Record: the disposition chained to the latest
  // one, its check_id required to be a row with hash check_sha256.
  virtual long long RecordDisposition(const Disposition& d) = 0;
  virtual std::vector<Disposition> Dispositions() = 0;  // in id order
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
// InitHistory's PostgreSQL part: the store opened (tables made or migrated), then the grants.
InitResult InitPostgres(const std::string& url, const HistoryRoles& roles,
                        const HistoryOptions& options);

}  // namespace lensqc::qc::history_internal
