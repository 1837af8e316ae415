// Real data, one camera: OpenCV's vtest.avi (pedestrians, still camera). The depth-flow
// pipeline's flow-only mode (backward DIS flow -> MovingObjects::process_flow_only) must find
// moving regions where OpenCV's HOG people detector finds people.
#include <filesystem>
#include <iostream>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>
#include <opencv2/videoio.hpp>

#include "daemon/core/dense_optical_flow.hpp"
#include "daemon/core/moving_objects.hpp"

namespace stereoflow {
namespace {

TEST(VtestFlowRegions, MovingRegionsWherePeopleAre) {
  const std::string path = std::string(STEREOFLOW_OPENCV_DATA_DIR) + "/vtest.avi";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " not found (opencv-doc)";
  cv::VideoCapture cap(path);
  ASSERT_TRUE(cap.isOpened()) << path;

  cv::HOGDescriptor hog;
  hog.setSVMDetector(cv::HOGDescriptor::getDefaultPeopleDetector());
  DenseOpticalFlow flow;
  // A still camera: no geometry needed for the flow-only mode.
  MovingObjects regions_finder(DisparityGeometry{}, MovingObjects::Params{});
  cv::Mat frame, gray, prev, f, valid;
  std::vector<ImageRegion> regions;
  int people = 0, covered = 0, frames_with_people = 0;
  for (int i = 0; i < 160 && cap.read(frame); ++i) {
    cv::cvtColor(frame, gray, cv::COLOR_BGR2GRAY);
    if (i % 20 == 19 && !prev.empty()) {
      flow.process(prev, gray, f, valid);
      regions_finder.process_flow_only(f, valid, regions);
      std::vector<cv::Rect> found;
      std::vector<double> weights;
      hog.detectMultiScale(gray, found, weights, 0.5, cv::Size(8, 8), cv::Size(), 1.05, 2.0);
      int here = 0;
      for (size_t k = 0; k < found.size(); ++k) {
        if (weights[k] < 0.8) continue;  // confident detections only
        ++people;
        ++here;
        // The person's centre lies in (or next to) a moving region.
        const cv::Point c = (found[k].tl() + found[k].br()) / 2;
        for (const ImageRegion& r : regions) {
          cv::Rect grown(r.bbox_px.x - 16, r.bbox_px.y - 16, r.bbox_px.width + 32,
                         r.bbox_px.height + 32);
          if (grown.contains(c)) {
            ++covered;
            break;
          }
        }
      }
      frames_with_people += here > 0;
      std::cout << "frame " << i << ": HOG people " << here << ", moving regions " << regions.size()
                << "\n";
    }
    gray.copyTo(prev);
  }
  std::cout << "HOG people " << people << ", with a moving region " << covered << "\n";
  ASSERT_GE(frames_with_people, 4);
  ASSERT_GT(people, 5);
  EXPECT_GE(covered, people * 8 / 10);
}

}  // namespace
}  // namespace stereoflow
