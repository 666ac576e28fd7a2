// The C ABI and the C++ wrapper against a real model and rendered image:
// in-memory frames (contiguous, strided, cv::Mat ROI) give the same result
// as the file path; every error path returns its code and a message; many
// threads on one model give the same results as one. Built and run by
// scripts/test-capi:
//
//   capi_test MODEL IMAGE NON_IMAGE_FILE THREADS ROUNDS
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "itertag.hpp"

namespace {

int failures = 0;

void expect(bool ok, const std::string& what) {
    if (!ok) {
        std::cerr << "FAIL: " << what << " (last error: " << itertag_last_error() << ")\n";
        ++failures;
    }
}

bool contains(const char* haystack, const char* needle) {
    return haystack != nullptr && std::strstr(haystack, needle) != nullptr;
}

// The JSON without its timings (they differ from run to run).
std::string without_timing(const std::string& json) {
    const std::string key = "\"timing_ms\":{";
    const auto start = json.find(key);
    if (start == std::string::npos) return json;
    const auto end = json.find('}', start);
    return json.substr(0, start) + json.substr(end + 1);
}

std::string detect_json(const ItertagModel* model, const uint8_t* pixels, int w, int h,
                        std::int64_t stride, const char* name) {
    ItertagResult* result = nullptr;
    if (itertag_detect(model, pixels, w, h, stride, &result) != ITERTAG_CODE_OK) {
        return std::string("error: ") + itertag_last_error();
    }
    char* json = nullptr;
    std::string out;
    if (itertag_result_json(result, name, &json) == ITERTAG_CODE_OK) {
        out = without_timing(json);
    } else {
        out = std::string("error: ") + itertag_last_error();
    }
    itertag_string_free(json);
    itertag_result_free(result);
    return out;
}

}  // namespace

int main(int argc, char** argv) {
    if (argc != 6 && argc != 8) {
        std::cerr << "usage: capi_test MODEL IMAGE NON_IMAGE_FILE THREADS ROUNDS [DATASET SCRATCH]\n"
                     "  (with DATASET, the dataset MODEL was trained on by `itertag train`, and a\n"
                     "  SCRATCH folder: training through the C ABI is checked too)\n";
        return 2;
    }
    const char* model_path = argv[1];
    const char* image_path = argv[2];
    const char* junk_path = argv[3];
    const int threads = std::atoi(argv[4]);
    const int rounds = std::atoi(argv[5]);

    ItertagModel* model = nullptr;
    if (itertag_model_open(model_path, &model) != ITERTAG_CODE_OK) {
        std::cerr << "cannot open the model: " << itertag_last_error() << "\n";
        return 1;
    }
    ItertagModelInfo info{};
    expect(itertag_model_info(model, &info) == ITERTAG_CODE_OK, "model info");
    const cv::Mat image = cv::imread(image_path, cv::IMREAD_UNCHANGED);
    expect(!image.empty() && image.type() == CV_8UC1, "test image is 8-bit greyscale");
    expect(static_cast<int>(info.camera_width) == image.cols &&
               static_cast<int>(info.camera_height) == image.rows,
           "model info gives the camera size");
    const int w = image.cols, h = image.rows;

    // The file path is the reference.
    ItertagResult* file_result = nullptr;
    expect(itertag_detect_file(model, image_path, &file_result) == ITERTAG_CODE_OK, "detect_file");
    char* json = nullptr;
    expect(itertag_result_json(file_result, image_path, &json) == ITERTAG_CODE_OK, "result json");
    const std::string reference = without_timing(json);
    itertag_string_free(json);
    expect(file_result->status == ITERTAG_STATUS_IDENTIFIED, "the test image is identified");
    expect(file_result->marker_count >= 4 && file_result->markers != nullptr, "marks reported");
    expect(file_result->has_pose && file_result->pose.tvec[2] > 0.0, "pose in front");
    expect(file_result->false_alarm_bound > 0.0 && file_result->false_alarm_bound < 1e-3,
           "false_alarm_bound below the acceptance threshold");
    expect(file_result->timing.decode > 0.0, "file decoding is timed");
    expect(info.max_false_alarms == 1e-3, "model info gives the default operating point");
    {
        // The operating point: just below this frame's bound rejects it,
        // just above keeps it; values outside (0, 1) are refused.
        const double bound = file_result->false_alarm_bound;
        const itertag::Model strict(model_path, bound * 0.99);
        expect(strict.max_false_alarms() == bound * 0.99, "C++: the operating point in use");
        expect(!strict.detect_file(image_path).identified(),
               "a threshold below the frame's bound rejects it");
        const itertag::Model loose(model_path, bound * 1.01);
        expect(loose.detect_file(image_path).identified(), "a threshold above the frame's bound keeps it");
        for (const double bad : {-1.0, 1.0, 2.0, std::nan("")}) {
            ItertagModelOptions options = itertag_model_options_default();
            options.max_false_alarms = bad;
            ItertagModel* refused = reinterpret_cast<ItertagModel*>(1);
            expect(itertag_model_open_with(model_path, &options, &refused) == ITERTAG_CODE_INVALID_ARGUMENT &&
                       refused == nullptr,
                   "max_false_alarms outside (0, 1) is refused");
            expect(std::string(itertag_last_error()).find("max_false_alarms") != std::string::npos,
                   "the message names max_false_alarms");
        }
        ItertagModel* own = nullptr;
        expect(itertag_model_open_with(model_path, nullptr, &own) == ITERTAG_CODE_OK, "NULL options: the bundle's own");
        ItertagModelInfo own_info{};
        expect(itertag_model_info(own, &own_info) == ITERTAG_CODE_OK && own_info.max_false_alarms == 1e-3,
               "NULL options keep 1e-3");
        itertag_model_free(own);
    }
    for (size_t i = 1; i < file_result->marker_count; ++i) {
        expect(file_result->markers[i - 1].id < file_result->markers[i].id, "markers by id");
    }
    itertag_result_free(file_result);

    // In-memory frames: contiguous, padded rows (last row unpadded), and a
    // region of interest inside a larger Mat, all read in place.
    const cv::Mat contiguous = image.clone();
    expect(detect_json(model, contiguous.data, w, h, w, image_path) == reference,
           "contiguous buffer equals the file path");
    const int stride = w + 13;
    std::vector<uint8_t> padded(static_cast<size_t>(stride) * (h - 1) + w, 77);
    for (int y = 0; y < h; ++y) std::memcpy(&padded[static_cast<size_t>(y) * stride], image.ptr(y), w);
    expect(detect_json(model, padded.data(), w, h, stride, image_path) == reference,
           "strided buffer equals the file path");
    cv::Mat big(h + 40, w + 64, CV_8UC1, cv::Scalar(200));
    image.copyTo(big(cv::Rect(31, 17, w, h)));
    const itertag::Model cpp_model(model_path);
    const itertag::Result roi = cpp_model.detect(big(cv::Rect(31, 17, w, h)));
    expect(without_timing(roi.json(image_path)) == reference, "cv::Mat ROI equals the file path");
    expect(roi.identified() && roi.pose().has_value() && !roi.markers().empty(), "C++ accessors");
    expect(roi.method() == "identifier" || roi.method() == "p3p_search", "method string");

    // Error paths.
    ItertagResult* result = reinterpret_cast<ItertagResult*>(1);
    expect(itertag_detect(model, nullptr, w, h, w, &result) == ITERTAG_CODE_NULL_ARGUMENT &&
               contains(itertag_last_error(), "pixels"),
           "NULL pixels");
    expect(result == nullptr, "out_result cleared");
    expect(itertag_detect(model, image.data, w, h, w, nullptr) == ITERTAG_CODE_NULL_ARGUMENT,
           "NULL out_result");
    expect(itertag_detect(model, image.data, 0, h, w, &result) == ITERTAG_CODE_INVALID_ARGUMENT,
           "zero width");
    expect(itertag_detect(model, image.data, w, -5, w, &result) == ITERTAG_CODE_INVALID_ARGUMENT &&
               contains(itertag_last_error(), "-5"),
           "negative height");
    expect(itertag_detect(model, image.data, w, h, w - 1, &result) == ITERTAG_CODE_INVALID_ARGUMENT &&
               contains(itertag_last_error(), "stride"),
           "stride below width");
    expect(itertag_detect(model, image.data, w, h, -w, &result) == ITERTAG_CODE_INVALID_ARGUMENT,
           "negative stride");
    expect(itertag_detect(model, image.data, w / 2, h / 2, w, &result) == ITERTAG_CODE_IMAGE &&
               contains(itertag_last_error(), "camera"),
           "frame of another size than the camera");
    expect(itertag_detect_file(model, junk_path, &result) == ITERTAG_CODE_IMAGE &&
               contains(itertag_last_error(), junk_path),
           "non-image file names the file");
    expect(itertag_detect_file(model, "/nonexistent/x.png", &result) == ITERTAG_CODE_IMAGE,
           "missing file");
    expect(itertag_model_info(model, nullptr) == ITERTAG_CODE_NULL_ARGUMENT, "NULL out_info");
    try {
        itertag::Model bad("/nonexistent/model");
        expect(false, "C++: opening a missing model throws");
    } catch (const itertag::Error& e) {
        expect(e.code() == ITERTAG_CODE_MODEL && contains(e.what(), "/nonexistent/model"),
               "C++: itertag::Error carries the code and message");
    }
    try {
        cpp_model.detect(cv::Mat(h, w, CV_8UC3, cv::Scalar(0, 0, 0)));
        expect(false, "C++: a colour Mat throws");
    } catch (const itertag::Error& e) {
        expect(e.code() == ITERTAG_CODE_INVALID_ARGUMENT, "C++: colour Mat is an invalid argument");
    }

    // The tracker: the first frame is detected in full, the same frame
    // again is found in the windows its pose predicts ("tracked") with the
    // same ids; a frame of the wrong size is an error and ends the track;
    // reset() forgets the part.
    {
        itertag::Tracker tracker(cpp_model);
        const itertag::Result first = tracker.track(contiguous);
        expect(first.identified() && first.method() != "tracked", "tracker: first frame in full");
        const itertag::Result again = tracker.track(contiguous);
        expect(again.identified() && again.method() == "tracked",
               "tracker: the same frame again is tracked (method " + again.method() + ")");
        std::vector<int> ids_first, ids_again;
        for (const auto& m : first.markers()) ids_first.push_back(static_cast<int>(m.id));
        for (const auto& m : again.markers()) ids_again.push_back(static_cast<int>(m.id));
        expect(ids_first == ids_again, "tracker: the tracked frame has the full detection's ids");
        try {
            tracker.track(cv::Mat(h / 2, w / 2, CV_8UC1, cv::Scalar(0)));
            expect(false, "tracker: a frame of the wrong size throws");
        } catch (const itertag::Error& e) {
            expect(e.code() == ITERTAG_CODE_IMAGE, "tracker: wrong size is an image error");
        }
        const itertag::Result after = tracker.track(contiguous);
        expect(after.identified() && after.method() != "tracked",
               "tracker: after a failed frame, a full detection");
        tracker.reset();
        expect(tracker.track(contiguous).method() != "tracked", "tracker: reset forgets the part");
        ItertagTracker* raw = nullptr;
        expect(itertag_tracker_create(nullptr, &raw) == ITERTAG_CODE_NULL_ARGUMENT && raw == nullptr,
               "tracker: NULL model");
        expect(itertag_tracker_create(model, nullptr) == ITERTAG_CODE_NULL_ARGUMENT,
               "tracker: NULL out_tracker");
        expect(itertag_tracker_create(model, &raw) == ITERTAG_CODE_OK && raw != nullptr,
               "tracker: created");
        expect(itertag_tracker_track(raw, nullptr, w, h, w, &result) == ITERTAG_CODE_NULL_ARGUMENT &&
                   result == nullptr,
               "tracker: NULL pixels");
        expect(itertag_tracker_track(nullptr, contiguous.data, w, h, w, &result) ==
                   ITERTAG_CODE_NULL_ARGUMENT,
               "tracker: NULL tracker");
        expect(itertag_tracker_track(raw, contiguous.data, w, h, w, nullptr) ==
                   ITERTAG_CODE_NULL_ARGUMENT,
               "tracker: NULL out_result");
        itertag_tracker_free(raw);
        // A tracker holds on to its model: the model handle may go first
        // (valgrind checks there is no use after free).
        ItertagModel* short_lived = nullptr;
        expect(itertag_model_open(model_path, &short_lived) == ITERTAG_CODE_OK, "model reopened");
        expect(itertag_tracker_create(short_lived, &raw) == ITERTAG_CODE_OK, "tracker of it");
        itertag_model_free(short_lived);
        expect(itertag_tracker_track(raw, contiguous.data, w, h, w, &result) == ITERTAG_CODE_OK &&
                   result != nullptr && result->status == ITERTAG_STATUS_IDENTIFIED,
               "tracker: tracks after its model handle is freed");
        itertag_result_free(result);
        result = nullptr;
        itertag_tracker_free(raw);
        itertag_tracker_free(nullptr);
        itertag_tracker_reset(nullptr);
    }

    // Messages are per thread: another thread's failure does not touch ours.
    expect(itertag_detect(model, image.data, 0, 0, 0, &result) == ITERTAG_CODE_INVALID_ARGUMENT,
           "prime an error");
    const std::string mine = itertag_last_error();
    std::thread other([&] { itertag_detect_file(model, "/nonexistent/y.png", &result); });
    other.join();
    expect(mine == itertag_last_error(), "last error is per thread");

    // Many threads on one model give the single-thread result.
    std::atomic<int> mismatches{0};
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t) {
        pool.emplace_back([&, t] {
            // Alternate the contiguous and the strided buffer.
            for (int r = 0; r < rounds; ++r) {
                const bool strided = (t + r) % 2 == 1;
                const std::string got =
                    strided ? detect_json(model, padded.data(), w, h, stride, image_path)
                            : detect_json(model, contiguous.data, w, h, w, image_path);
                if (got != reference) ++mismatches;
            }
        });
    }
    for (auto& t : pool) t.join();
    expect(mismatches.load() == 0, std::to_string(mismatches.load()) + " of " +
                                       std::to_string(threads * rounds) +
                                       " threaded detections differ from the reference");

    if (argc == 8) {
        // Training through the C ABI gives the bundle `itertag train` made of
        // the same dataset (seed 1): the same detection, byte for byte.
        const char* dataset = argv[6];
        const std::string trained = std::string(argv[7]) + "/c_trained";
        expect(itertag_train(dataset, trained.c_str(), 1, true) == ITERTAG_CODE_OK,
               std::string("itertag_train: ") + itertag_last_error());
        expect(itertag_train(dataset, trained.c_str(), 1, false) == ITERTAG_CODE_INVALID_ARGUMENT &&
                   contains(itertag_last_error(), "earlier model bundle") &&
                   contains(itertag_last_error(), "--force"),
               "itertag_train refuses to replace a bundle without force");
        expect(itertag_train(dataset, dataset, 1, true) == ITERTAG_CODE_INVALID_ARGUMENT &&
                   contains(itertag_last_error(), "input"),
               std::string("itertag_train refuses to write over its dataset, even with force: ") +
                   itertag_last_error());
        expect(itertag_train(dataset, image_path, 1, true) == ITERTAG_CODE_INVALID_ARGUMENT,
               "itertag_train refuses a file of the dataset as out");
        ItertagModel* c_model = nullptr;
        expect(itertag_model_open(trained.c_str(), &c_model) == ITERTAG_CODE_OK,
               "the C-trained bundle opens");
        expect(c_model != nullptr && detect_json(c_model, contiguous.data, w, h, w, image_path) == reference,
               "the C-trained bundle detects as the CLI-trained one");
        itertag_model_free(c_model);
        try {
            itertag::train("/nonexistent/dataset", trained, 1, true);
            expect(false, "C++: training on a missing dataset throws");
        } catch (const itertag::Error& e) {
            expect(e.code() == ITERTAG_CODE_TRAINING && contains(e.what(), "/nonexistent/dataset"),
                   "C++: a training failure names the dataset");
        }
        expect(itertag_train(nullptr, trained.c_str(), 1, true) == ITERTAG_CODE_NULL_ARGUMENT,
               "NULL dataset");
    }

    itertag_model_free(model);
    if (failures == 0) {
        std::cout << "capi_test: all checks passed (" << threads << " threads x " << rounds
                  << " rounds)\n";
    }
    return failures == 0 ? 0 : 1;
}
