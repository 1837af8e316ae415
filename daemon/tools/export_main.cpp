// stereoflow-export SEQ OUT.mcap: a sequence (and a run's results) as one MCAP file.
#include <cstdio>
#include <iostream>

#include <CLI/CLI.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/tools/mcap_export.hpp"
#include "daemon/tools/progress.hpp"

using namespace stereoflow;

int main(int argc, char** argv) {
  CLI::App app{
      "Writes a sequence directory (a recording of stereoflowd or a stereoflow-sim scene) as one "
      "MCAP file that Foxglove and the other MCAP tools open: both cameras' frames "
      "(/camera/left/image, /camera/right/image; foxglove.CompressedImage with the PNG/JPEG files "
      "as they are, or foxglove.RawImage with --raw-images), their calibrations "
      "(/camera/*/calibration), the camera transforms (/tf: world -> camera_left -> "
      "camera_right), the control requests of control.yaml as JSON (/control) and, with "
      "--results, the flow summaries (/flow/summary, stereoflow.v1.FlowSummaryMsg) and points "
      "(/flow/points, foxglove.PointCloud). Log times are the capture times. Chunked and indexed.",
      "stereoflow-export"};
  std::string seq, out;
  McapExportOptions opt;
  std::string results;
  size_t chunk_kib = opt.chunk_bytes >> 10;
  app.add_option("SEQ", seq, "sequence directory (calib.yaml, frames.csv, left/, right/)")
      ->required();
  app.add_option("OUT", out, "the MCAP file to write")->required();
  app.add_option("--results", results,
                 "a stereoflow-run output directory (results.csv, points/) to include");
  app.add_flag("--raw-images", opt.raw_images,
               "decode the frames and store them as 8-bit gray foxglove.RawImage");
  app.add_option("--chunk-kib", chunk_kib, "close a chunk once its records reach this size (KiB)")
      ->capture_default_str()
      ->check(CLI::Range(size_t{16}, size_t{1} << 20));
  CLI11_PARSE(app, argc, argv);
  opt.results_dir = results;
  opt.chunk_bytes = chunk_kib << 10;
  try {
    Progress progress("stereoflow-export", "frames");
    const McapExportStats st = export_mcap(
        seq, out, opt, [&](int64_t done, int64_t total) { progress.update(done, total); });
    std::cout << out << ": " << st.messages << " messages in " << st.chunks << " chunks\n";
    for (const auto& [topic, n] : st.per_topic) std::cout << "  " << topic << ": " << n << "\n";
  } catch (const InputError& e) {
    std::cerr << "stereoflow-export: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "stereoflow-export: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
