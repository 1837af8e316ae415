#include "daemon/io/dynamics_csv.hpp"

#include "daemon/core/input_error.hpp"
#include "daemon/io/csv.hpp"

namespace stereoflow {

namespace {

const std::vector<std::string> kDynamicsColumns = {"index",
                                                   "t_ns",
                                                   "fit",
                                                   "inlier_share",
                                                   "residual_rms_m",
                                                   "landing",
                                                   "landing_x",
                                                   "landing_y",
                                                   "landing_z",
                                                   "crossing_x",
                                                   "crossing_y",
                                                   "crossing_z",
                                                   "landing_sigma_m",
                                                   "exit_vx",
                                                   "exit_vy",
                                                   "exit_vz",
                                                   "exit_speed_mps",
                                                   "speed_source",
                                                   "flow_speed_mps",
                                                   "texture_speed_ratio",
                                                   "rate_m3ps"};
const std::vector<std::string> kTruthColumns = {
    "index",         "t_ns",      "stream",   "exit_x",     "exit_y",     "exit_z",
    "exit_vx",       "exit_vy",   "exit_vz",  "landing_x",  "landing_y",  "landing_z",
    "rim_speed_mps", "rate_m3ps", "crossing", "crossing_x", "crossing_y", "crossing_z"};

bool to_bool(const CsvReader& csv, const std::string& f, const char* column) {
  const int64_t v = csv.to_int(f, column);
  if (v != 0 && v != 1)
    throw InputError(csv.where(), std::string("column ") + column + ": expected 0 or 1");
  return v == 1;
}

}  // namespace

std::vector<DynamicsRow> read_dynamics(const std::filesystem::path& path) {
  CsvReader csv(path, kDynamicsColumns);
  std::vector<DynamicsRow> rows;
  std::vector<std::string> f;
  while (csv.next(f)) {
    if (f.size() < kDynamicsColumns.size()) throw InputError(csv.where(), "too few columns");
    DynamicsRow r;
    r.index = csv.to_int(f[0], "index");
    r.t_ns = csv.to_int(f[1], "t_ns");
    r.fit = f[2];
    r.inlier_share = csv.to_double(f[3], "inlier_share");
    r.residual_rms_m = csv.to_double(f[4], "residual_rms_m");
    r.landing = to_bool(csv, f[5], "landing");
    for (int k = 0; k < 3; ++k) r.landing_point[k] = csv.to_double(f[6 + k], "landing");
    for (int k = 0; k < 3; ++k) r.crossing_point[k] = csv.to_double(f[9 + k], "crossing");
    r.landing_sigma_m = csv.to_double(f[12], "landing_sigma_m");
    for (int k = 0; k < 3; ++k) r.exit_velocity[k] = csv.to_double(f[13 + k], "exit_v");
    r.exit_speed_mps = csv.to_double(f[16], "exit_speed_mps");
    r.speed_source = f[17];
    r.flow_speed_mps = csv.to_double(f[18], "flow_speed_mps");
    r.texture_speed_ratio = csv.to_double(f[19], "texture_speed_ratio");
    r.rate_m3ps = csv.to_double(f[20], "rate_m3ps");
    rows.push_back(r);
  }
  return rows;
}

std::vector<TruthDynamicsRow> read_truth_dynamics(const std::filesystem::path& path) {
  CsvReader csv(path, kTruthColumns);
  std::vector<TruthDynamicsRow> rows;
  std::vector<std::string> f;
  while (csv.next(f)) {
    if (f.size() < kTruthColumns.size()) throw InputError(csv.where(), "too few columns");
    TruthDynamicsRow r;
    r.index = csv.to_int(f[0], "index");
    r.t_ns = csv.to_int(f[1], "t_ns");
    r.stream = to_bool(csv, f[2], "stream");
    for (int k = 0; k < 3; ++k) {
      r.exit_point[k] = csv.to_double(f[3 + k], "exit");
      r.exit_velocity[k] = csv.to_double(f[6 + k], "exit_v");
      r.landing_point[k] = csv.to_double(f[9 + k], "landing");
    }
    r.rim_speed_mps = csv.to_double(f[12], "rim_speed_mps");
    r.rate_m3ps = csv.to_double(f[13], "rate_m3ps");
    r.crossing = to_bool(csv, f[14], "crossing");
    for (int k = 0; k < 3; ++k) r.crossing_point[k] = csv.to_double(f[15 + k], "crossing");
    rows.push_back(r);
  }
  return rows;
}

void write_truth_dynamics(const std::filesystem::path& path,
                          const std::vector<TruthDynamicsRow>& rows) {
  std::FILE* f = std::fopen(path.string().c_str(), "w");
  if (!f) throw InputError(path.string(), "cannot open for writing");
  std::string header;
  for (const std::string& c : kTruthColumns) header += (header.empty() ? "" : ",") + c;
  std::fprintf(f, "%s\n", header.c_str());
  for (const TruthDynamicsRow& r : rows)
    std::fprintf(
        f,
        "%lld,%lld,%d,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.9g,%d,%.6f,%.6f,%.6f\n",
        static_cast<long long>(r.index), static_cast<long long>(r.t_ns), r.stream ? 1 : 0,
        r.exit_point[0], r.exit_point[1], r.exit_point[2], r.exit_velocity[0], r.exit_velocity[1],
        r.exit_velocity[2], r.landing_point[0], r.landing_point[1], r.landing_point[2],
        r.rim_speed_mps, r.rate_m3ps, r.crossing ? 1 : 0, r.crossing_point[0], r.crossing_point[1],
        r.crossing_point[2]);
  const bool ok = std::fflush(f) == 0 && !std::ferror(f);
  std::fclose(f);
  if (!ok) throw InputError(path.string(), "write failed");
}

DynamicsWriter::DynamicsWriter(const std::filesystem::path& path) {
  f_ = std::fopen(path.string().c_str(), "w");
  if (!f_) throw InputError(path.string(), "cannot open for writing");
  std::string header;
  for (const std::string& c : kDynamicsColumns) header += (header.empty() ? "" : ",") + c;
  std::fprintf(f_, "%s\n", header.c_str());
}

DynamicsWriter::~DynamicsWriter() {
  if (f_) std::fclose(f_);
}

void DynamicsWriter::add(const DynamicsRow& r) {
  std::fprintf(f_,
               "%lld,%lld,%s,%.4f,%.6f,%d,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.5f,%.5f,%.5f,%.5f,%"
               "s,%.5f,%.4f,%.9g\n",
               static_cast<long long>(r.index), static_cast<long long>(r.t_ns), r.fit.c_str(),
               r.inlier_share, r.residual_rms_m, r.landing ? 1 : 0, r.landing_point[0],
               r.landing_point[1], r.landing_point[2], r.crossing_point[0], r.crossing_point[1],
               r.crossing_point[2], r.landing_sigma_m, r.exit_velocity[0], r.exit_velocity[1],
               r.exit_velocity[2], r.exit_speed_mps, r.speed_source.c_str(), r.flow_speed_mps,
               r.texture_speed_ratio, r.rate_m3ps);
  std::fflush(f_);
}

}  // namespace stereoflow
