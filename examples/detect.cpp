// Example: open a model bundle, detect in image files, print the results.
//
//   itertag-detect-example MODEL IMAGE...
//
// Prints one detection-result JSON line per image on standard output (the
// data contract's object, as `itertag detect` prints it) and a short
// summary per image on standard error. 8-bit greyscale images are read
// with OpenCV and passed to the library as a cv::Mat (the in-memory path a
// camera driver uses); other formats go through itertag's own decoder.
// Exit code: 0, or 1 if any image failed, 2 on bad usage.
#include <cstdio>
#include <iostream>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "itertag.hpp"

int main(int argc, char** argv) {
    if (argc < 3) {
        std::cerr << "usage: " << argv[0] << " MODEL IMAGE...\n"
                  << "  MODEL  a model bundle folder from `itertag train`\n";
        return 2;
    }
    try {
        const itertag::Model model(argv[1]);
        int failures = 0;
        for (int i = 2; i < argc; ++i) {
            const char* path = argv[i];
            try {
                const cv::Mat image = cv::imread(path, cv::IMREAD_UNCHANGED);
                const itertag::Result result =
                    (!image.empty() && image.type() == CV_8UC1) ? model.detect(image)
                                                                : model.detect_file(path);
                std::cout << result.json(path) << "\n";
                std::cerr << path << ": ";
                if (auto pose = result.pose()) {
                    std::cerr << "identified " << result.markers().size() << " marks, t = ("
                              << pose->tvec[0] << ", " << pose->tvec[1] << ", " << pose->tvec[2]
                              << ") mm, rms " << pose->reprojection_rms_px << " px\n";
                } else {
                    std::cerr << (result.status() == itertag::Status::Rejected ? "rejected"
                                                                                : "not found")
                              << " (" << result.reason() << ")\n";
                }
            } catch (const itertag::Error& e) {
                std::cerr << "error: " << e.what() << "\n";
                ++failures;
            }
        }
        return failures == 0 ? 0 : 1;
    } catch (const itertag::Error& e) {
        std::cerr << "error: " << e.what() << "\n";
        return 1;
    }
}
