// lgd_runner: run an lgdkit export on one image, without Python.
//
//   lgd_runner MODEL.ts|MODEL.pt2 IMAGE "PROMPT" [--seed N] [--top-k N] [--threads N] [--runs N [--warmup N]]
//
// Loads the artifact written by `lgdkit export` with libtorch, reads IMAGE (binary PPM/PGM always; PNG, JPEG,
// BMP, TIFF, ... too when built with OpenCV), calls forward(image uint8 [H, W, 3], prompt, seed) -> [K, 6]
// and prints one JSON line in the format of `lgdkit detect --json`. A TorchScript export (.ts) is one module
// with that forward. An AOTInductor package (.pt2, `lgdkit export --format pt2`) holds two compiled programs,
// text and query, and a scripted frontend (the tokenizer, the letterbox and the mapping back to the original
// pixels, lgdkit.export_pt2.Frontend); the runner chains them as lgdkit's Pt2Predictor does. Its output:
//   {"source": IMAGE, "prompt": ..., "model": MODEL.ts, "grasps": [{"x", "y", "w", "h", "theta", "score"}...],
//    "timing_ms": {...}}
// Grasps are in the original image's pixels, best first. Errors a user can cause print one line on stderr
// and exit 2 (as lgdkit does).
//
// --runs N (timing mode): after the first call, --warmup more untimed calls (default 2: TorchScript profiles an
// entry point's first call and optimises it during the second, both slow), then N timed calls of
// forward (the prompt encoded each call) and, where the artifact has them, N of infer_tokens with the prompt
// encoded once (encode_prompt): "latency_ms" gets their p50 / p95 (the percentiles of `lgdkit bench latency`).

#include <ATen/Parallel.h>
#include <caffe2/serialize/inline_container.h>
#include <torch/csrc/inductor/aoti_package/model_package_loader.h>
#include <torch/script.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#ifdef LGD_WITH_OPENCV
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#endif

namespace {

constexpr std::size_t kMaxPromptChars = 1000;  // lgdkit.detect.MAX_PROMPT_CHARS

struct UserError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// An RGB image, uint8, row-major [height, width, 3].
struct Image {
  int64_t height = 0, width = 0;
  std::vector<uint8_t> rgb;
};

// ---- a minimal binary PPM (P6) / PGM (P5) reader, 8- or 16-bit ------------------------------------------

int64_t read_header_int(std::istream& in, const std::string& path) {
  // Skips whitespace and '#' comments, then reads one decimal number.
  int c = in.get();
  while (c != EOF && (std::isspace(c) || c == '#')) {
    if (c == '#') {
      while (c != EOF && c != '\n') c = in.get();
    }
    c = in.get();
  }
  if (c == EOF || !std::isdigit(c)) throw UserError(path + " has a malformed PPM/PGM header.");
  int64_t v = 0;
  while (c != EOF && std::isdigit(c)) {
    v = v * 10 + (c - '0');
    if (v > (int64_t{1} << 31)) throw UserError(path + " has a malformed PPM/PGM header.");
    c = in.get();
  }
  return v;  // the single whitespace after the number has been consumed
}

Image read_pnm(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char magic[2] = {0, 0};
  in.read(magic, 2);
  if (!in || magic[0] != 'P' || (magic[1] != '5' && magic[1] != '6')) {
    throw UserError(path + " is not a binary PPM/PGM image (P6/P5); this runner was built without OpenCV.");
  }
  const int channels = magic[1] == '6' ? 3 : 1;
  Image img;
  img.width = read_header_int(in, path);
  img.height = read_header_int(in, path);
  const int64_t maxval = read_header_int(in, path);
  if (maxval <= 0 || maxval > 65535) throw UserError(path + " has an invalid PPM/PGM maximum value.");
  const int bytes = maxval > 255 ? 2 : 1;
  const int64_t n = img.width * img.height * channels;
  std::vector<uint8_t> raw(static_cast<std::size_t>(n * bytes));
  in.read(reinterpret_cast<char*>(raw.data()), static_cast<std::streamsize>(raw.size()));
  if (in.gcount() != static_cast<std::streamsize>(raw.size())) throw UserError(path + " is truncated.");
  img.rgb.resize(static_cast<std::size_t>(img.width * img.height * 3));
  for (int64_t p = 0; p < img.width * img.height; ++p) {
    for (int c = 0; c < 3; ++c) {
      const int64_t i = p * channels + (channels == 3 ? c : 0);
      double v = bytes == 2 ? (raw[2 * i] << 8 | raw[2 * i + 1]) : raw[i];
      // As lgdkit.imageio (OpenCV) reads it: 16-bit samples / 257 (65535 -> 255); no stretching by maxval.
      if (bytes == 2) v /= 257.0;
      img.rgb[static_cast<std::size_t>(p * 3 + c)] = static_cast<uint8_t>(std::lround(std::min(255.0, v)));
    }
  }
  return img;
}

#ifdef LGD_WITH_OPENCV
Image read_opencv(const std::string& path) {
  cv::Mat m = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (m.empty()) throw UserError(path + " is not an image OpenCV can decode.");
  if (m.depth() == CV_16U) {
    m.convertTo(m, CV_8U, 1.0 / 257.0);
  } else if (m.depth() != CV_8U) {
    throw UserError(path + " has an unsupported pixel type.");
  }
  cv::Mat rgb;
  if (m.channels() == 1) {
    cv::cvtColor(m, rgb, cv::COLOR_GRAY2RGB);
  } else if (m.channels() == 3) {
    cv::cvtColor(m, rgb, cv::COLOR_BGR2RGB);
  } else if (m.channels() == 4) {  // alpha composited on white, as lgdkit.imageio does
    cv::Mat out(m.rows, m.cols, CV_8UC3);
    for (int y = 0; y < m.rows; ++y) {
      for (int x = 0; x < m.cols; ++x) {
        const cv::Vec4b px = m.at<cv::Vec4b>(y, x);
        const double a = px[3] / 255.0;
        for (int c = 0; c < 3; ++c) {
          out.at<cv::Vec3b>(y, x)[2 - c] = static_cast<uint8_t>(std::lround(px[c] * a + 255.0 * (1.0 - a)));
        }
      }
    }
    rgb = out;
  } else {
    throw UserError(path + " has an unsupported number of channels.");
  }
  Image img;
  img.height = rgb.rows;
  img.width = rgb.cols;
  img.rgb.assign(rgb.data, rgb.data + rgb.total() * 3);
  return img;
}
#endif

Image read_image(const std::string& path) {
  std::ifstream probe(path, std::ios::binary | std::ios::ate);
  if (!probe) throw UserError("image file not found: " + path);
  if (probe.tellg() == 0) throw UserError("image file is empty (0 bytes): " + path);
  probe.close();
#ifdef LGD_WITH_OPENCV
  Image img = read_opencv(path);
#else
  Image img = read_pnm(path);
#endif
  if (img.height < 2 || img.width < 2) {
    throw UserError("image " + path + " is " + std::to_string(img.width) + "x" + std::to_string(img.height) +
                    " pixels; both sides must be at least 2.");
  }
  return img;
}

// ---- JSON output, formatted as Python's json.dumps formats lgdkit's values -------------------------------

// A float32 as Python prints float(str(numpy.float32(v))): the shortest digits that round-trip the float32,
// fixed notation for exponents -4..15 (with at least one decimal), else d.ddde+XX.
std::string py_float(float v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "Infinity" : "-Infinity";
  char buf[64];
  auto res = std::to_chars(buf, buf + sizeof(buf), v, std::chars_format::scientific);
  std::string sci(buf, res.ptr);
  const std::size_t e = sci.find('e');
  std::string mant = sci.substr(0, e);
  const int exp10 = std::stoi(sci.substr(e + 1));
  std::string sign;
  if (mant[0] == '-') {
    sign = "-";
    mant = mant.substr(1);
  }
  std::string digits;
  for (char c : mant) {
    if (c != '.') digits += c;
  }
  if (exp10 < -4 || exp10 >= 16) {
    std::string out = sign + digits.substr(0, 1);
    if (digits.size() > 1) out += "." + digits.substr(1);
    char ebuf[16];
    std::snprintf(ebuf, sizeof(ebuf), "e%c%02d", exp10 < 0 ? '-' : '+', std::abs(exp10));
    return out + ebuf;
  }
  const int point = exp10 + 1;  // digits before the decimal point
  std::string intpart, frac;
  if (point <= 0) {
    intpart = "0";
    frac = std::string(static_cast<std::size_t>(-point), '0') + digits;
  } else if (static_cast<std::size_t>(point) >= digits.size()) {
    intpart = digits + std::string(static_cast<std::size_t>(point) - digits.size(), '0');
  } else {
    intpart = digits.substr(0, static_cast<std::size_t>(point));
    frac = digits.substr(static_cast<std::size_t>(point));
  }
  return sign + intpart + "." + (frac.empty() ? "0" : frac);
}

// A JSON string as json.dumps writes it (ensure_ascii): non-ASCII as \uXXXX, surrogate pairs above U+FFFF.
std::string json_string(const std::string& s) {
  std::string out = "\"";
  char buf[16];
  for (std::size_t i = 0; i < s.size();) {
    const auto c = static_cast<unsigned char>(s[i]);
    uint32_t cp = c;
    std::size_t len = 1;
    if (c >= 0xF8 || (c >= 0x80 && c < 0xC0)) throw UserError("a text argument is not valid UTF-8.");
    if (c >= 0xF0) {
      len = 4, cp = c & 0x07;
    } else if (c >= 0xE0) {
      len = 3, cp = c & 0x0F;
    } else if (c >= 0xC0) {
      len = 2, cp = c & 0x1F;
    }
    if (len > 1) {
      if (i + len > s.size()) throw UserError("a text argument is not valid UTF-8.");
      for (std::size_t k = 1; k < len; ++k) cp = cp << 6 | (static_cast<unsigned char>(s[i + k]) & 0x3F);
    }
    i += len;
    switch (cp) {
      case '"': out += "\\\""; continue;
      case '\\': out += "\\\\"; continue;
      case '\n': out += "\\n"; continue;
      case '\r': out += "\\r"; continue;
      case '\t': out += "\\t"; continue;
      case '\b': out += "\\b"; continue;
      case '\f': out += "\\f"; continue;
      default: break;
    }
    if (cp < 0x20 || (cp >= 0x7F && cp < 0x10000)) {
      std::snprintf(buf, sizeof(buf), "\\u%04x", cp);
      out += buf;
    } else if (cp >= 0x10000) {
      const uint32_t v = cp - 0x10000;
      std::snprintf(buf, sizeof(buf), "\\u%04x\\u%04x", 0xD800 + (v >> 10), 0xDC00 + (v & 0x3FF));
      out += buf;
    } else {
      out += static_cast<char>(cp);
    }
  }
  return out + "\"";
}

std::string validate_prompt(const std::string& prompt) {
  const auto first = prompt.find_first_not_of(" \t\n\r\f\v");
  if (first == std::string::npos) {
    throw UserError("the prompt is empty: say what to grasp, e.g. \"grasp the knife by its handle\".");
  }
  const auto last = prompt.find_last_not_of(" \t\n\r\f\v");
  std::string text = prompt.substr(first, last - first + 1);
  std::size_t chars = 0;  // code points, as Python counts them
  for (unsigned char c : text) chars += (c & 0xC0) != 0x80;
  if (chars > kMaxPromptChars) {
    throw UserError("the prompt has " + std::to_string(chars) + " characters; the limit is " +
                    std::to_string(kMaxPromptChars) + ".");
  }
  return text;
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

std::string ms(double v) {
  std::ostringstream os;
  os.precision(3);
  os << std::fixed << v;
  return os.str();
}

// The q-quantile of ``xs`` as lgdkit.bench._pct takes it: the sorted value at round(q * (n - 1)), rounding
// half to even as Python's round() does.
double percentile(std::vector<double> xs, double q) {
  std::sort(xs.begin(), xs.end());
  const auto i = static_cast<std::size_t>(std::nearbyint(q * static_cast<double>(xs.size() - 1)));
  return xs[std::min(i, xs.size() - 1)];
}

template <typename F>
std::vector<double> time_calls(F&& call, int64_t warmup, int64_t runs) {
  for (int64_t i = 0; i < warmup; ++i) call();
  std::vector<double> out;
  for (int64_t i = 0; i < runs; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    call();
    out.push_back(ms_since(t0));
  }
  return out;
}

std::string p50_p95(const std::vector<double>& xs) {
  return "{\"p50\": " + ms(percentile(xs, 0.5)) + ", \"p95\": " + ms(percentile(xs, 0.95)) + "}";
}

// ---- the two kinds of export ------------------------------------------------------------------------------

// forward(image, prompt, seed) -> [K, 6], and the same query with the prompt encoded once (timing mode).
struct Model {
  virtual ~Model() = default;
  virtual torch::Tensor forward(const torch::Tensor& image, const std::string& prompt, int64_t seed) = 0;
  // The prompt's token states and mask, then the query from them; false where the export cannot split them.
  virtual bool encode(const std::string& prompt, torch::Tensor& tokens, torch::Tensor& mask) = 0;
  virtual void infer_tokens(const torch::Tensor& image, const torch::Tensor& tokens, const torch::Tensor& mask,
                            int64_t seed) = 0;
};

struct TorchScriptModel : Model {
  torch::jit::Module module;

  explicit TorchScriptModel(const std::string& path) {
    torch::jit::ExtraFilesMap extra{{"config.json", ""}, {"lgdkit_version.txt", ""}};
    try {
      module = torch::jit::load(path, torch::kCPU, extra);
    } catch (const c10::Error&) {
      throw UserError(path + " is not a TorchScript file (corrupted, or not written by `lgdkit export`).");
    }
    if (extra["lgdkit_version.txt"].empty() || extra["config.json"].empty()) {
      throw UserError(path + " is not an lgdkit export (no config.json / lgdkit_version.txt inside).");
    }
    module.eval();
  }
  torch::Tensor forward(const torch::Tensor& image, const std::string& prompt, int64_t seed) override {
    return module.forward({image, prompt, seed}).toTensor();
  }
  bool encode(const std::string& prompt, torch::Tensor& tokens, torch::Tensor& mask) override {
    if (!module.find_method("encode_prompt") || !module.find_method("infer_tokens")) return false;
    const auto enc = module.get_method("encode_prompt")({prompt}).toTuple();
    tokens = enc->elements()[0].toTensor();
    mask = enc->elements()[1].toTensor();
    return true;
  }
  void infer_tokens(const torch::Tensor& image, const torch::Tensor& tokens, const torch::Tensor& mask,
                    int64_t seed) override {
    module.get_method("infer_tokens")({image, tokens, mask, seed});
  }
};

std::string base64_decode(const std::string& in) {
  static const std::string abc = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve(in.size() / 4 * 3);
  uint32_t acc = 0;
  int bits = 0;
  for (char c : in) {
    if (c == '=') break;
    const auto v = abc.find(c);
    if (v == std::string::npos) {
      if (std::isspace(static_cast<unsigned char>(c))) continue;
      throw std::invalid_argument("not base64");
    }
    acc = (acc << 6) | static_cast<uint32_t>(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out += static_cast<char>((acc >> bits) & 0xFF);
    }
  }
  return out;
}

constexpr const char* kFrontendRecord = "extra/frontend.ts.b64";  // lgdkit.export_pt2.FRONTEND_FILE

struct Pt2Model : Model {
  torch::jit::Module frontend;
  std::unique_ptr<torch::inductor::AOTIModelPackageLoader> text, query;
  bool has_text = true;

  Pt2Model(const std::string& path, int64_t threads) {
    std::string b64;
    try {
      caffe2::serialize::PyTorchStreamReader reader(path);
      if (!reader.hasRecord(kFrontendRecord)) {
        throw UserError(path + " has no C++ frontend (" + kFrontendRecord + "): an lgdkit pt2 export from "
                        "before the runner read them, or not one at all; re-export it with `lgdkit export "
                        "--format pt2`.");
      }
      const auto rec = reader.getRecord(kFrontendRecord);
      b64.assign(static_cast<const char*>(std::get<0>(rec).get()), std::get<1>(rec));
    } catch (const c10::Error&) {
      throw UserError(path + " is not a PT2 package (a corrupt or foreign file).");
    }
    try {
      std::istringstream ts(base64_decode(b64));
      frontend = torch::jit::load(ts, torch::kCPU);
    } catch (const std::exception&) {
      throw UserError(path + ": its C++ frontend (" + kFrontendRecord + ") does not load; re-export it.");
    }
    frontend.eval();
    has_text = frontend.get_method("text_program")({}).toBool();
    const int64_t compiled = frontend.get_method("threads")({}).toInt();
    if (threads > 0 && threads != compiled) {
      std::cerr << "lgd_runner: warning: " << path << " was compiled for " << compiled << " threads; --threads "
                << threads << " does not change its kernels (re-export it with --threads " << threads << ")"
                << std::endl;
    }
    if (threads <= 0) at::set_num_threads(static_cast<int>(compiled));
    try {
      if (has_text) text = std::make_unique<torch::inductor::AOTIModelPackageLoader>(path, "text");
      query = std::make_unique<torch::inductor::AOTIModelPackageLoader>(path, "query");
    } catch (const c10::Error& e) {
      const std::string msg = e.what_without_backtrace();
      throw UserError(path + ": its compiled programs do not load (" + msg.substr(0, msg.find('\n')) +
                      "); a pt2 package needs the torch version that compiled it.");
    }
  }
  bool encode(const std::string& prompt, torch::Tensor& tokens, torch::Tensor& mask) override {
    if (!has_text) {
      const auto none = frontend.get_method("no_text_tokens")({}).toTuple();
      tokens = none->elements()[0].toTensor();
      mask = none->elements()[1].toTensor();
      return true;
    }
    const torch::Tensor ids = frontend.get_method("tokenize")({prompt}).toTensor();
    tokens = text->run({ids})[0];
    mask = torch::ones(ids.sizes(), torch::kBool);
    return true;
  }
  torch::Tensor query_grasps(const torch::Tensor& image, const torch::Tensor& tokens, const torch::Tensor& mask,
                             int64_t seed) {
    const auto prep = frontend.get_method("prepare")({image}).toTuple();
    const auto out = query->run({prep->elements()[0].toTensor(), tokens, mask,
                                 torch::scalar_tensor(seed, torch::kLong)});
    return frontend.get_method("finish")({out[0], prep->elements()[1], image.size(0), image.size(1)}).toTensor();
  }
  torch::Tensor forward(const torch::Tensor& image, const std::string& prompt, int64_t seed) override {
    torch::Tensor tokens, mask;
    encode(prompt, tokens, mask);
    return query_grasps(image, tokens, mask, seed);
  }
  void infer_tokens(const torch::Tensor& image, const torch::Tensor& tokens, const torch::Tensor& mask,
                    int64_t seed) override {
    query_grasps(image, tokens, mask, seed);
  }
};

bool ends_with(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

int64_t parse_int(const std::string& flag, const char* value) {
  char* end = nullptr;
  const long long v = std::strtoll(value, &end, 10);
  if (end == value || *end != '\0') throw UserError(flag + " needs an integer, got '" + value + "'.");
  return v;
}

int run(int argc, char** argv) {
  std::vector<std::string> positional;
  int64_t seed = 0, top_k = -1, threads = 0, runs = 0, warmup = 2;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::cout << "usage: lgd_runner MODEL.ts|MODEL.pt2 IMAGE \"PROMPT\" [--seed N] [--top-k N] [--threads N] "
                   "[--runs N [--warmup N]]\n";
      return 0;
    }
    if (a == "--seed" || a == "--top-k" || a == "--threads" || a == "--runs" || a == "--warmup") {
      if (i + 1 >= argc) throw UserError(a + " needs a value.");
      const int64_t v = parse_int(a, argv[++i]);
      (a == "--seed" ? seed : a == "--top-k" ? top_k : a == "--threads" ? threads : a == "--runs" ? runs
                                                                                     : warmup) = v;
    } else {
      positional.push_back(a);
    }
  }
  if (positional.size() != 3) {
    throw UserError("usage: lgd_runner MODEL.ts|MODEL.pt2 IMAGE \"PROMPT\" [--seed N] [--top-k N] [--threads N] "
                    "[--runs N [--warmup N]]");
  }
  const std::string& model_path = positional[0];
  const std::string& image_path = positional[1];
  const std::string prompt = validate_prompt(positional[2]);
  if (top_k == 0 || top_k < -1) throw UserError("--top-k must be at least 1.");
  if (runs < 0 || runs > 100000 || warmup < 0 || warmup > 100000) {
    throw UserError("--runs and --warmup must be between 0 and 100000.");
  }
  if (threads > 0) at::set_num_threads(static_cast<int>(threads));

  const auto t_start = std::chrono::steady_clock::now();
  const Image img = read_image(image_path);
  const double read_ms = ms_since(t_start);

  auto t0 = std::chrono::steady_clock::now();
  if (!std::ifstream(model_path, std::ios::binary)) throw UserError("model file not found: " + model_path);
  std::unique_ptr<Model> model;
  if (ends_with(model_path, ".pt2")) {
    model = std::make_unique<Pt2Model>(model_path, threads);
  } else {
    model = std::make_unique<TorchScriptModel>(model_path);
  }
  const double load_ms = ms_since(t0);

  t0 = std::chrono::steady_clock::now();
  torch::Tensor out;
  {
    c10::InferenceMode guard;
    torch::Tensor image = torch::from_blob(const_cast<uint8_t*>(img.rgb.data()), {img.height, img.width, 3},
                                           torch::kUInt8);
    out = model->forward(image, prompt, seed);
  }
  const double forward_ms = ms_since(t0);
  const double total_ms = ms_since(t_start);  // one query's figures, before any timing runs
  std::string latency;
  if (runs > 0) {
    c10::InferenceMode guard;
    torch::Tensor image = torch::from_blob(const_cast<uint8_t*>(img.rgb.data()), {img.height, img.width, 3},
                                           torch::kUInt8);
    const auto each = time_calls([&] { model->forward(image, prompt, seed); }, warmup, runs);
    latency = ", \"latency_ms\": {\"runs\": " + std::to_string(runs) + ", \"warmup\": " + std::to_string(warmup) +
              ", \"threads\": " + std::to_string(at::get_num_threads()) + ", \"prompt_each_call\": " + p50_p95(each);
    torch::Tensor tokens, mask;
    if (model->encode(prompt, tokens, mask)) {
      const auto cached = time_calls([&] { model->infer_tokens(image, tokens, mask, seed); }, warmup, runs);
      latency += ", \"cached_prompt\": " + p50_p95(cached);
    }
    latency += "}";
  }
  if (out.dim() != 2 || out.size(1) != 6) {
    throw UserError(model_path + " returned a tensor of shape " + std::to_string(out.dim()) +
                    "-D; an lgdkit export returns [K, 6].");
  }
  out = out.to(torch::kCPU, torch::kFloat32).contiguous();
  int64_t k = out.size(0);
  if (top_k > 0 && top_k < k) k = top_k;
  const float* g = out.data_ptr<float>();

  static const char* keys[6] = {"x", "y", "w", "h", "theta", "score"};
  std::string s = "{\"source\": " + json_string(image_path) + ", \"prompt\": " + json_string(prompt) +
                  ", \"model\": " + json_string(model_path) + ", \"grasps\": [";
  for (int64_t r = 0; r < k; ++r) {
    s += r ? ", {" : "{";
    for (int c = 0; c < 6; ++c) {
      s += (c ? ", \"" : "\"") + std::string(keys[c]) + "\": " + py_float(g[r * 6 + c]);
    }
    s += "}";
  }
  s += "], \"timing_ms\": {\"read\": " + ms(read_ms) + ", \"load\": " + ms(load_ms) +
       ", \"forward\": " + ms(forward_ms) + ", \"total\": " + ms(total_ms) + "}" + latency + "}";
  std::cout << s << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const UserError& e) {
    std::cerr << "lgd_runner: error: " << e.what() << std::endl;
    return 2;
  } catch (const c10::Error& e) {
    // A failure inside the model (e.g. an image it cannot take): the first line of libtorch's message.
    const std::string msg = e.what_without_backtrace();
    std::cerr << "lgd_runner: error: the model failed: " << msg.substr(0, msg.find('\n')) << std::endl;
    return 1;
  }
}
