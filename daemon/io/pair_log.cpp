#include "daemon/io/pair_log.hpp"

#include <cstdio>

#include "daemon/core/input_error.hpp"
#include "daemon/io/csv.hpp"

namespace stereoflow {

std::vector<StereoPairer::Decision> load_pair_log(const std::filesystem::path& path) {
  CsvReader csv(path, {"t_left_ns", "t_right_ns"});
  std::vector<StereoPairer::Decision> out;
  std::vector<std::string> f;
  while (csv.next(f)) {
    StereoPairer::Decision d;
    d.t_left_ns = csv.to_int(f[0], "t_left_ns");
    d.t_right_ns = f[1].empty() ? StereoPairer::kUnpaired : csv.to_int(f[1], "t_right_ns");
    if (!out.empty() && d.t_left_ns <= out.back().t_left_ns)
      throw InputError(csv.where(), "column t_left_ns: must increase");
    out.push_back(d);
  }
  return out;
}

void save_pair_log(const std::filesystem::path& path,
                   const std::vector<StereoPairer::Decision>& pairs) {
  std::FILE* f = std::fopen(path.string().c_str(), "w");
  if (!f) throw InputError(path.string(), "cannot open for writing");
  std::fputs("t_left_ns,t_right_ns\n", f);
  for (const auto& d : pairs) {
    if (d.t_right_ns == StereoPairer::kUnpaired)
      std::fprintf(f, "%lld,\n", static_cast<long long>(d.t_left_ns));
    else
      std::fprintf(f, "%lld,%lld\n", static_cast<long long>(d.t_left_ns),
                   static_cast<long long>(d.t_right_ns));
  }
  const bool ok = std::ferror(f) == 0;
  if (std::fclose(f) != 0 || !ok) throw InputError(path.string(), "write failed");
}

}  // namespace stereoflow
