#include "pipelines/serve.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <thread>

#include "core/contact_sheet.h"
#include "core/error.h"
#include "core/files.h"
#include "pipelines/info.h"
#include "pipelines/manifest.h"
#include "pipelines/report.h"

namespace tide::pipelines {
namespace {

namespace fs = std::filesystem;

/// The page: a frame, the sheet, the stages and the plots, refreshed from status.json as the
/// shot advances. The body's data-first-frame and data-newest-frame attributes say which frame the
/// page showed when it loaded and which it shows now (a headless browser checks them).
const char* kPage = R"HTML(<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>tide: live shot</title>
<style>
body{font-family:sans-serif;margin:24px auto;max-width:1180px;color:#222;background:#fafafa}
h1{margin-bottom:4px}.sub{color:#666;margin-top:0}
table{border-collapse:collapse;margin:12px 0}td,th{border:1px solid #ccc;padding:4px 10px;text-align:right}
th{background:#eee}td:first-child,th:first-child{text-align:left}
.row{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}
img{max-width:100%;border:1px solid #ddd}.plots{display:flex;flex-wrap:wrap;gap:12px}
svg.plot{background:#fff;border:1px solid #ddd}svg .title{font-size:14px;font-weight:bold}
svg .frame{fill:none;stroke:#888}svg .grid{stroke:#eee}svg .ytick{font-size:11px;text-anchor:end}
svg .xtick{font-size:11px;text-anchor:middle}svg .xlabel,svg .ylabel{font-size:12px;text-anchor:middle;fill:#555}
svg .legend{font-size:12px;text-anchor:end}
</style></head>
<body data-first-frame="" data-newest-frame="">
<h1 id="name">tide shot</h1><p class="sub" id="state">connecting...</p>
<table id="stages"><tr><th>stage</th><th>frames done</th><th>failed</th><th>s/frame</th><th>ETA</th></tr></table>
<div class="row">
<div><h2>Newest frame <span id="frame-number"></span></h2><img id="frame" alt="newest frame"></div>
<div><h2>Contact sheet so far</h2><img id="sheet" alt="contact sheet"></div>
</div>
<h2>Over time</h2><div class="plots" id="plots"></div>
<script>
(function(){
  var shown = 0, rendered = -1, frames = -1, first = null;
  function eta(s){ if (s === null) return '--'; s = Math.round(s);
    return s >= 60 ? Math.floor(s/60) + 'm' + ('0' + s%60).slice(-2) + 's' : s + 's'; }
  function update(s){
    document.getElementById('name').textContent = s.name;
    document.getElementById('state').textContent = (s.writing ? s.writing : 'nobody is writing this shot') +
      ' - updated ' + new Date().toLocaleTimeString();
    var t = document.getElementById('stages');
    while (t.rows.length > 1) t.deleteRow(1);
    s.stages.forEach(function(st){
      var r = t.insertRow(); [st.stage, st.done + ' / ' + s.frames, st.failed,
        st.mean_s === null ? '--' : st.mean_s.toFixed(2), st.done === s.frames ? 'done' : eta(st.eta_s)].forEach(function(v){
        r.insertCell().textContent = v; }); });
    if (first === null) { first = s.newest_frame; document.body.setAttribute('data-first-frame', first); }
    if (s.newest_frame && s.newest_frame !== shown) {
      shown = s.newest_frame;
      document.getElementById('frame').src = 'frame/' + shown + '.png';
      document.getElementById('frame-number').textContent = '(frame ' + shown + ')';
      document.body.setAttribute('data-newest-frame', shown);
    }
    var done = s.stages.reduce(function(a, st){ return a + st.done; }, 0);
    if (s.rendered !== rendered) {
      rendered = s.rendered;
      if (rendered > 0) document.getElementById('sheet').src = 'sheet.png?rendered=' + rendered;
    }
    if (done !== frames) {
      frames = done;
      fetch('plots', {cache: 'no-store'}).then(function(r){ return r.text(); }).then(function(svg){
        document.getElementById('plots').innerHTML = svg; });
    }
  }
  // Each request returns as soon as a newer frame is rendered, or after two seconds with the
  // stages' progress, so a new picture shows at once without asking many times a second.
  function poll(){
    fetch('status.json?newer_than=' + shown, {cache: 'no-store'}).then(function(r){ return r.json(); })
      .then(function(s){ update(s); setTimeout(poll, 250); })
      .catch(function(){ document.getElementById('state').textContent = 'the server has stopped';
        setTimeout(poll, 2000); });
  }
  poll();
})();
</script>
</body></html>
)HTML";

/// frames_done, failed and the mean wall time of a stage's records.
struct StageCount {
    int done = 0, failed = 0;
    double wall_s = 0;
};

StageCount count_stage(const Manifest& m, const std::string& stage, int total) {
    StageCount c;
    for (int f = 1; f <= total; ++f) {
        const Json* e = m.frame_entry(stage, f);
        if (!e) continue;
        const std::string status = e->value("status", "");
        if (status == "done") ++c.done, c.wall_s += e->value("wall_s", 0.0);
        if (status == "failed") ++c.failed;
    }
    return c;
}

struct Response {
    int code = 200;
    std::string type = "text/plain; charset=utf-8";
    std::string body;
};

Response not_found(const std::string& what) { return {404, "text/plain; charset=utf-8", what}; }

/// The rendered frame of "/frame/N.png", read as it is on disk.
Response frame_png(const fs::path& shot_dir, const std::string& name) {
    const std::string digits = name.substr(0, name.size() - 4);
    if (digits.empty() || digits.size() > 6 ||
        digits.find_first_not_of("0123456789") != std::string::npos)
        return not_found("no such frame");
    const fs::path file = frame_path(shot_dir / "render", "frame", std::stoi(digits), "png");
    if (!fs::exists(file)) return not_found("frame not rendered");
    return {200, "image/png", read_text_file(file)};
}

/// status.json?newer_than=N: the status once a frame after N is rendered, or after two
/// seconds; at once without `newer_than`.
std::string status_newer_than(const fs::path& shot_dir, const std::string& path,
                              const std::atomic<bool>& stop) {
    long shown = -1;
    if (const auto at = path.find("?newer_than="); at != std::string::npos) {
        const std::string value = path.substr(at + 12);
        if (!value.empty() && value.size() < 10 &&
            value.find_first_not_of("0123456789") == std::string::npos)
            shown = std::stol(value);
    }
    // Every record is a manifest save (an atomic rename), so the status is read again only
    // when the file has changed, not on every look.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
    auto written = [&] {
        std::error_code ec;
        return fs::last_write_time(shot_dir / "manifest.json", ec);
    };
    auto seen = written();
    Json status = live_status(shot_dir);
    while (shown >= 0 && status["newest_frame"].get<long>() <= shown && !stop &&
           std::chrono::steady_clock::now() < deadline) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        if (const auto now = written(); now != seen) {
            seen = now;
            status = live_status(shot_dir);
        }
    }
    return status.dump() + "\n";
}

Response respond(const fs::path& shot_dir, const std::string& path, const std::atomic<bool>& stop) {
    const std::string route = path.substr(0, path.find('?'));
    if (route == "/" || route == "/index.html") return {200, "text/html; charset=utf-8", kPage};
    if (route == "/status.json")
        return {200, "application/json", status_newer_than(shot_dir, path, stop)};
    if (route == "/plots") {
        std::string svg;
        for (const auto& plot : shot_plots(shot_dir)) svg += plot_svg(plot);
        return {200, "image/svg+xml", svg};
    }
    if (route == "/sheet.png") {
        SheetRow row = rendered_frames_row(shot_dir / "render", 6);
        if (row.frames.empty()) return not_found("no frame rendered yet");
        return {200, "image/png", encode_png(contact_sheet({row}, 240), "contact sheet")};
    }
    const std::string frame_prefix = "/frame/";
    if (route.rfind(frame_prefix, 0) == 0 && route.size() > frame_prefix.size() + 4 &&
        route.compare(route.size() - 4, 4, ".png") == 0)
        return frame_png(shot_dir, route.substr(frame_prefix.size()));
    return not_found("not found");
}

void send_all(int fd, const std::string& data) {
    for (std::size_t sent = 0; sent < data.size();) {
        const ssize_t n = ::send(fd, data.data() + sent, data.size() - sent, MSG_NOSIGNAL);
        if (n <= 0) return;  // the browser went away
        sent += std::size_t(n);
    }
}

/// Reads one request (its head only: the page sends no bodies) and answers it.
void handle(int fd, const fs::path& shot_dir, const std::atomic<bool>& stop) {
    std::string request;
    char buffer[4096];
    while (request.find("\r\n\r\n") == std::string::npos && request.size() < 16384) {
        pollfd p{fd, POLLIN, 0};
        if (::poll(&p, 1, 2000) <= 0) return;
        const ssize_t n = ::recv(fd, buffer, sizeof buffer, 0);
        if (n <= 0) return;
        request.append(buffer, std::size_t(n));
    }
    const auto method_end = request.find(' ');
    const auto path_end = request.find(' ', method_end + 1);
    const std::string method = request.substr(0, method_end);
    Response r;
    if (method_end == std::string::npos || path_end == std::string::npos)
        r = {400, "text/plain; charset=utf-8", "bad request"};
    else if (method != "GET" && method != "HEAD")
        r = {405, "text/plain; charset=utf-8", "only GET"};
    else {
        try {
            r = respond(shot_dir, request.substr(method_end + 1, path_end - method_end - 1), stop);
        } catch (const std::exception& e) {  // a file caught half-written, a manifest moved
            r = {503, "text/plain; charset=utf-8", e.what()};
        }
    }
    const char* reason = r.code == 200   ? "OK"
                         : r.code == 404 ? "Not Found"
                         : r.code == 405 ? "Method Not Allowed"
                         : r.code == 400 ? "Bad Request"
                                         : "Service Unavailable";
    std::string head = "HTTP/1.1 " + std::to_string(r.code) + " " + reason +
                       "\r\nContent-Type: " + r.type +
                       "\r\nContent-Length: " + std::to_string(r.body.size()) +
                       "\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n";
    send_all(fd, method == "HEAD" ? head : head + r.body);
}

/// Closes a socket when it goes out of scope.
struct Socket {
    int fd;
    ~Socket() {
        if (fd >= 0) ::close(fd);
    }
};

}  // namespace

Json live_status(const fs::path& shot_dir) {
    if (!fs::exists(shot_dir / "manifest.json"))
        return {{"name", shot_dir.filename().string()},
                {"frames", 0},
                {"stages", Json::array()},
                {"newest_frame", 0},
                {"rendered", 0},
                {"writing", "waiting for the shot to start"}};
    const Manifest m(shot_dir);
    const Json& scene = m.json().value("scene", Json::object());
    const int total = scene.contains("time") ? scene["time"].value("frames", 0) : 0;
    Json stages = Json::array();
    for (const char* stage : {"simulate", "surface", "render"}) {
        const StageCount c = count_stage(m, stage, total);
        // The mean of the frames done so far, times the frames still to do.
        const Json mean = c.done > 0 ? Json(c.wall_s / c.done) : Json();
        const Json eta = c.done > 0 ? Json(c.wall_s / c.done * (total - c.done)) : Json();
        stages.push_back({{"stage", stage},
                          {"done", c.done},
                          {"failed", c.failed},
                          {"mean_s", mean},
                          {"eta_s", eta}});
    }
    int newest = 0, rendered = 0;
    for (int f = 1; f <= total; ++f)
        if (m.frame("render", f) && fs::exists(frame_path(shot_dir / "render", "frame", f, "png")))
            newest = f, ++rendered;
    return {{"name", scene.value("name", shot_dir.filename().string())},
            {"frames", total},
            {"stages", stages},
            {"newest_frame", newest},
            {"rendered", rendered},
            {"writing", shot_writer(shot_dir)}};
}

void serve_shot(const fs::path& shot_dir, const ServeOptions& options,
                const std::atomic<bool>& stop,
                const std::function<void(const std::string&)>& listening) {
    const std::string where = options.host + ":" + std::to_string(options.port);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_port = htons(std::uint16_t(options.port));
    const std::string host = options.host == "localhost" ? "127.0.0.1" : options.host;
    if (::inet_pton(AF_INET, host.c_str(), &address.sin_addr) != 1)
        throw ConfigError("--host " + options.host +
                          ": expected an IPv4 address such as 127.0.0.1");
    Socket server{::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0)};
    if (server.fd < 0) throw IoError(std::string("serve: socket: ") + std::strerror(errno));
    const int on = 1;
    ::setsockopt(server.fd, SOL_SOCKET, SO_REUSEADDR, &on, sizeof on);
    if (::bind(server.fd, reinterpret_cast<const sockaddr*>(&address), sizeof address) != 0)
        throw IoError("serve: cannot listen on " + where + ": " + std::strerror(errno) +
                      (errno == EADDRINUSE ? " (choose another --port, or 0 for any)" : ""));
    if (::listen(server.fd, 16) != 0)
        throw IoError("serve: listen on " + where + ": " + std::strerror(errno));
    socklen_t length = sizeof address;
    ::getsockname(server.fd, reinterpret_cast<sockaddr*>(&address), &length);
    listening("http://" + host + ":" + std::to_string(ntohs(address.sin_port)) + "/");
    // A thread per connection: a status request may wait for the shot while the page loads
    // its pictures. Each sees `stop` within a fifth of a second; the loop waits for them.
    std::atomic<int> active{0};
    while (!stop) {
        pollfd p{server.fd, POLLIN, 0};
        if (::poll(&p, 1, 200) <= 0) continue;  // a signal, or nobody: look at `stop` again
        const int fd = ::accept4(server.fd, nullptr, nullptr, SOCK_CLOEXEC);
        if (fd < 0) continue;
        ++active;
        std::thread([fd, shot_dir, &stop, &active] {
            {
                Socket client{fd};
                handle(client.fd, shot_dir, stop);
            }
            --active;
        }).detach();
    }
    while (active > 0) std::this_thread::sleep_for(std::chrono::milliseconds(20));
}

}  // namespace tide::pipelines
