// itertag C++17 wrapper: RAII handles and exceptions over the C ABI in
// itertag.h. Header-only; link with -litertag (pkg-config itertag, or the
// CMake target itertag::itertag).
//
//   itertag::Model model("models/knuckle");
//   itertag::Result r = model.detect(pixels, width, height, stride);
//   if (r.status() == itertag::Status::Identified) { ... r.pose() ... }
//
// With OpenCV: include <opencv2/core.hpp> before this header (or define
// ITERTAG_WITH_OPENCV) and Model::detect(const cv::Mat&) takes an 8-bit
// single-channel Mat, region-of-interest views included, read in place.
//
// Errors throw itertag::Error (code() and what(): the library's message).
// Threads: a Model may be used from many threads at once (detect is
// const); a Result is an independent value.
#ifndef ITERTAG_HPP
#define ITERTAG_HPP

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "itertag.h"

#if defined(ITERTAG_WITH_OPENCV) || defined(CV_VERSION)
#include <opencv2/core.hpp>
#define ITERTAG_HPP_OPENCV 1
#endif

namespace itertag {

/// A failed call: the C code and the library's message.
class Error : public std::runtime_error {
public:
    Error(ItertagCode code, const std::string& message)
        : std::runtime_error(message), code_(code) {}
    /// The C ABI's code (never ITERTAG_CODE_OK).
    ItertagCode code() const noexcept { return code_; }

private:
    ItertagCode code_;
};

namespace detail {
inline void check(ItertagCode code) {
    if (code != ITERTAG_CODE_OK) {
        const char* message = itertag_last_error();
        throw Error(code, message != nullptr ? std::string(message) : std::string());
    }
}
}  // namespace detail

/// What happened to a frame.
enum class Status { Identified, Rejected, NotFound };

/// One identified marker.
struct Marker {
    std::uint32_t id;
    double x;
    double y;
    double score;
};

/// A pose: p_camera = R(rvec) * p_object + tvec (radians, millimetres).
struct Pose {
    std::array<double, 3> rvec;
    std::array<double, 3> tvec;
    double reprojection_rms_px;
};

/// The result of one frame (move-only; frees itself).
class Result {
public:
    explicit Result(ItertagResult* raw) noexcept : raw_(raw) {}
    Result(Result&& other) noexcept : raw_(std::exchange(other.raw_, nullptr)) {}
    Result& operator=(Result&& other) noexcept {
        if (this != &other) {
            itertag_result_free(raw_);
            raw_ = std::exchange(other.raw_, nullptr);
        }
        return *this;
    }
    Result(const Result&) = delete;
    Result& operator=(const Result&) = delete;
    ~Result() { itertag_result_free(raw_); }

    Status status() const {
        switch (raw().status) {
            case ITERTAG_STATUS_IDENTIFIED: return Status::Identified;
            case ITERTAG_STATUS_REJECTED: return Status::Rejected;
            default: return Status::NotFound;
        }
    }
    bool identified() const { return status() == Status::Identified; }
    /// Identified markers by increasing id (empty unless identified).
    std::vector<Marker> markers() const {
        std::vector<Marker> out;
        out.reserve(raw().marker_count);
        for (std::size_t i = 0; i < raw().marker_count; ++i) {
            const ItertagMarker& m = raw().markers[i];
            out.push_back(Marker{m.id, m.x, m.y, m.score});
        }
        return out;
    }
    /// The pose, when identified.
    std::optional<Pose> pose() const {
        if (!raw().has_pose) return std::nullopt;
        const ItertagPose& p = raw().pose;
        return Pose{{p.rvec[0], p.rvec[1], p.rvec[2]},
                    {p.tvec[0], p.tvec[1], p.tvec[2]},
                    p.reprojection_rms_px};
    }
    std::size_t candidates() const { return raw().candidates; }
    std::size_t kept() const { return raw().kept; }
    /// The bound on false alarms of the accepted identification (an
    /// expected number of false identifications per frame of clutter, not
    /// a probability), when identified.
    std::optional<double> false_alarm_bound() const {
        if (std::isnan(raw().false_alarm_bound)) return std::nullopt;
        return raw().false_alarm_bound;
    }
    /// The uniqueness test's runner-up bound, when one was found.
    std::optional<double> runner_up_false_alarm_bound() const {
        if (std::isnan(raw().runner_up_false_alarm_bound)) return std::nullopt;
        return raw().runner_up_false_alarm_bound;
    }
    bool pose_ambiguous() const { return raw().pose_ambiguous; }
    /// "identifier" or "p3p_search" when identified, else empty.
    std::string method() const { return raw().method ? raw().method : ""; }
    /// Why the frame was rejected or not found, else empty.
    std::string reason() const { return raw().reason ? raw().reason : ""; }
    const ItertagTiming& timing() const { return raw().timing; }
    /// The data contract's detection-result JSON (one line); `file` names
    /// the image (nullptr: the path given to detect_file, or "").
    std::string json(const char* file = nullptr) const {
        char* text = nullptr;
        detail::check(itertag_result_json(raw_, file, &text));
        std::string out(text);
        itertag_string_free(text);
        return out;
    }
    /// The C struct (valid while this Result lives).
    const ItertagResult& raw() const {
        if (raw_ == nullptr) throw Error(ITERTAG_CODE_NULL_ARGUMENT, "itertag::Result: moved from");
        return *raw_;
    }

private:
    ItertagResult* raw_;
};

/// Trains a model bundle from a labelled dataset folder into the folder
/// `out` (as `itertag train` does; `force` replaces an earlier bundle,
/// never the dataset or a folder of other files). Throws `itertag::Error`
/// on failure (code `ITERTAG_CODE_TRAINING`; a string that is not UTF-8 or
/// an `out` that would replace what it must not, checked before any work:
/// `ITERTAG_CODE_INVALID_ARGUMENT`).
inline void train(const std::string& dataset, const std::string& out, std::uint64_t seed = 1,
                  bool force = false) {
    detail::check(itertag_train(dataset.c_str(), out.c_str(), seed, force));
}

/// An open model bundle (move-only; frees itself). detect() is const and
/// may run on many threads at once.
class Model {
public:
    explicit Model(const std::string& path) {
        detail::check(itertag_model_open(path.c_str(), &raw_));
    }
    /// Opens the bundle at an operating point of one's own: an identification
    /// is accepted only when its false-alarm bound is below `max_false_alarms`
    /// (in (0, 1), e.g. 1e-6; 0 keeps the bundle's own). Throws
    /// `itertag::Error` (`ITERTAG_CODE_INVALID_ARGUMENT`) on a value outside.
    Model(const std::string& path, double max_false_alarms) {
        ItertagModelOptions options = itertag_model_options_default();
        options.max_false_alarms = max_false_alarms;
        detail::check(itertag_model_open_with(path.c_str(), &options, &raw_));
    }
    Model(Model&& other) noexcept : raw_(std::exchange(other.raw_, nullptr)) {}
    Model& operator=(Model&& other) noexcept {
        if (this != &other) {
            itertag_model_free(raw_);
            raw_ = std::exchange(other.raw_, nullptr);
        }
        return *this;
    }
    Model(const Model&) = delete;
    Model& operator=(const Model&) = delete;
    ~Model() { itertag_model_free(raw_); }

    ItertagModelInfo info() const {
        ItertagModelInfo info{};
        detail::check(itertag_model_info(raw_, &info));
        return info;
    }
    /// The operating point in use (the threshold on the false-alarm bound).
    double max_false_alarms() const { return info().max_false_alarms; }
    /// Detects in an 8-bit greyscale frame, row y at pixels + y * stride.
    Result detect(const std::uint8_t* pixels, int width, int height, std::ptrdiff_t stride) const {
        ItertagResult* out = nullptr;
        detail::check(itertag_detect(raw_, pixels, width, height, static_cast<std::int64_t>(stride), &out));
        return Result(out);
    }
    /// Detects in an image file (PNG, JPEG, TIFF; decoded as `itertag detect` does).
    Result detect_file(const std::string& path) const {
        ItertagResult* out = nullptr;
        detail::check(itertag_detect_file(raw_, path.c_str(), &out));
        return Result(out);
    }
#ifdef ITERTAG_HPP_OPENCV
    /// Detects in an 8-bit single-channel Mat (ROIs read in place).
    Result detect(const cv::Mat& image) const {
        if (image.empty() || image.type() != CV_8UC1 || image.dims != 2) {
            throw Error(ITERTAG_CODE_INVALID_ARGUMENT,
                        "itertag::Model::detect: expected a non-empty 2-D CV_8UC1 cv::Mat");
        }
        return detect(image.ptr<std::uint8_t>(0), image.cols, image.rows,
                      static_cast<std::ptrdiff_t>(image.step[0]));
    }
#endif
    /// The C handle (valid while this Model lives).
    const ItertagModel* raw() const noexcept { return raw_; }

private:
    ItertagModel* raw_ = nullptr;
};

/// Follows one part through the frames of one video stream (move-only;
/// frees itself; it holds on to the model, which may go first). track() is
/// not for two threads at once; use one Tracker per stream. Every result is verified
/// on its own frame: the last frames' poses only say where to look first
/// (`method() == "tracked"` when that was enough).
class Tracker {
public:
    explicit Tracker(const Model& model) {
        detail::check(itertag_tracker_create(model.raw(), &raw_));
    }
    Tracker(Tracker&& other) noexcept : raw_(std::exchange(other.raw_, nullptr)) {}
    Tracker& operator=(Tracker&& other) noexcept {
        if (this != &other) {
            itertag_tracker_free(raw_);
            raw_ = std::exchange(other.raw_, nullptr);
        }
        return *this;
    }
    Tracker(const Tracker&) = delete;
    Tracker& operator=(const Tracker&) = delete;
    ~Tracker() { itertag_tracker_free(raw_); }

    /// Tracks the next 8-bit greyscale frame, row y at pixels + y * stride.
    Result track(const std::uint8_t* pixels, int width, int height, std::ptrdiff_t stride) {
        ItertagResult* out = nullptr;
        detail::check(itertag_tracker_track(raw_, pixels, width, height,
                                            static_cast<std::int64_t>(stride), &out));
        return Result(out);
    }
#ifdef ITERTAG_HPP_OPENCV
    /// Tracks the next frame, an 8-bit single-channel Mat (ROIs read in place).
    Result track(const cv::Mat& image) {
        if (image.empty() || image.type() != CV_8UC1 || image.dims != 2) {
            throw Error(ITERTAG_CODE_INVALID_ARGUMENT,
                        "itertag::Tracker::track: expected a non-empty 2-D CV_8UC1 cv::Mat");
        }
        return track(image.ptr<std::uint8_t>(0), image.cols, image.rows,
                     static_cast<std::ptrdiff_t>(image.step[0]));
    }
#endif
    /// Forgets the part: the next frame is detected in full (a new stream).
    void reset() noexcept { itertag_tracker_reset(raw_); }

private:
    ItertagTracker* raw_ = nullptr;
};

/// The library's version string.
inline std::string version() { return itertag_version(); }

}  // namespace itertag

#endif  // ITERTAG_HPP
