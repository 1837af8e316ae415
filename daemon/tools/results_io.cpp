#include "daemon/tools/results_io.hpp"

#include <cstdio>

#include "daemon/core/input_error.hpp"
#include "daemon/io/csv.hpp"

namespace stereoflow {

std::vector<ResultRow> read_results(const std::filesystem::path& path) {
  CsvReader csv(path, {"index", "t_ns", "flow", "n_points", "avg_x", "avg_y", "avg_z"});
  std::vector<ResultRow> rows;
  std::vector<std::string> f;
  while (csv.next(f)) {
    ResultRow r;
    r.index = csv.to_int(f[0], "index");
    r.t_ns = csv.to_int(f[1], "t_ns");
    const int64_t flow = csv.to_int(f[2], "flow");
    if (flow != 0 && flow != 1) throw InputError(csv.where(), "column flow: expected 0 or 1");
    r.flow = flow == 1;
    r.n_points = static_cast<int>(csv.to_int(f[3], "n_points"));
    if (r.flow)
      r.avg = {csv.to_double(f[4], "avg_x"), csv.to_double(f[5], "avg_y"),
               csv.to_double(f[6], "avg_z")};
    rows.push_back(r);
  }
  return rows;
}

ResultsWriter::ResultsWriter(const std::filesystem::path& path) {
  f_ = std::fopen(path.string().c_str(), "w");
  if (!f_) throw InputError(path.string(), "cannot open for writing");
  std::fputs("index,t_ns,flow,n_points,avg_x,avg_y,avg_z\n", f_);
}

ResultsWriter::~ResultsWriter() {
  if (f_) std::fclose(f_);
}

void ResultsWriter::add(const ResultRow& r) {
  if (r.flow)
    std::fprintf(f_, "%lld,%lld,1,%d,%.6f,%.6f,%.6f\n", static_cast<long long>(r.index),
                 static_cast<long long>(r.t_ns), r.n_points, r.avg[0], r.avg[1], r.avg[2]);
  else
    std::fprintf(f_, "%lld,%lld,0,%d,,,\n", static_cast<long long>(r.index),
                 static_cast<long long>(r.t_ns), r.n_points);
  std::fflush(f_);
}

}  // namespace stereoflow
