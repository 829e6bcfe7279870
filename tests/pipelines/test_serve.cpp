// tide serve: the live page of a shot, asked over HTTP as a browser does and loaded in
// headless Chromium while a shot runs.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <regex>
#include <thread>

#include "core/image.h"
#include "pipelines/serve.h"
#include "support/shot_runner.h"

namespace tide::pipelines {
namespace {

using namespace test;
using Clock = std::chrono::steady_clock;

/// A tide executable started in the background, stdout and stderr to `log`; killed when the
/// test leaves without waiting for it (a failed assertion), so no run outlives its test.
class Child {
  public:
    Child(const std::vector<std::string>& args, const fs::path& log) : pid(fork()) {
        if (pid != 0) return;
        std::freopen(log.c_str(), "w", stdout);
        std::freopen((log.string() + ".err").c_str(), "w", stderr);
        std::vector<char*> argv;
        const std::string program = kBin + "/" + args[0];
        argv.push_back(const_cast<char*>(program.c_str()));
        for (std::size_t i = 1; i < args.size(); ++i)
            argv.push_back(const_cast<char*>(args[i].c_str()));
        argv.push_back(nullptr);
        execv(program.c_str(), argv.data());
        _exit(127);
    }
    ~Child() {
        if (reaped) return;
        kill(pid, SIGKILL);
        waitpid(pid, nullptr, 0);
    }
    void signal(int sig) const { kill(pid, sig); }
    /// Waits for the exit; its status, or -1 when a signal ended it.
    int wait() {
        int status = 0;
        waitpid(pid, &status, 0);
        reaped = true;
        return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    }

    const pid_t pid;

  private:
    bool reaped = false;
};

/// The port `tide serve` printed it listens on, or 0 after 20 s.
int served_port(const fs::path& log) {
    const auto deadline = Clock::now() + std::chrono::seconds(20);
    std::smatch m;
    while (Clock::now() < deadline) {
        const std::string out = fs::exists(log) ? read_text_file(log) : "";
        if (std::regex_search(out, m, std::regex("http://127\\.0\\.0\\.1:(\\d+)/")))
            return std::stoi(m[1].str());
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return 0;
}

struct HttpReply {
    int code = 0;
    std::string type, body;
};

/// GET http://127.0.0.1:port/path, as one connection.
HttpReply http_get(int port, const std::string& path) {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(std::uint16_t(port));
    inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
    HttpReply reply;
    if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0) {
        const std::string request = "GET " + path + " HTTP/1.1\r\nHost: localhost\r\n\r\n";
        send(fd, request.data(), request.size(), 0);
        std::string response;
        char buffer[65536];
        for (ssize_t n; (n = recv(fd, buffer, sizeof buffer, 0)) > 0;)
            response.append(buffer, std::size_t(n));
        const auto head_end = response.find("\r\n\r\n");
        if (response.rfind("HTTP/1.1 ", 0) == 0 && head_end != std::string::npos) {
            reply.code = std::stoi(response.substr(9, 3));
            std::smatch m;
            const std::string head = response.substr(0, head_end);
            if (std::regex_search(head, m, std::regex("Content-Type: ([^\r]+)"))) reply.type = m[1];
            reply.body = response.substr(head_end + 4);
        }
    }
    close(fd);
    return reply;
}

TEST(Serve, TheLivePageFollowsAShotWhileItRuns) {
    const auto dir = temp_dir("serve");
    const auto shot = dir / "shot";
    // Served before the shot exists: the page waits for it.
    Child server({"tide", "serve", shot.string(), "--port", "0"}, dir / "serve.log");
    const int port = served_port(dir / "serve.log");
    ASSERT_GT(port, 0) << read_text_file(dir / "serve.log.err");
    EXPECT_EQ(Json::parse(http_get(port, "/status.json").body)["newest_frame"], 0);

    // A shot whose time goes to rendering (30 frames of a larger picture, on one thread), so
    // that frames keep coming while the page watches; held (SIGSTOP) once two are rendered.
    Child shot_run(
        {"tide", "run", kTiny, "--out", shot.string(), "--threads", "1", "--progress", "none", "-q",
         "--set", "time.frames=30", "render.resolution=[480,320]", "render.samples=4"},
        dir / "run.log");
    const auto deadline = Clock::now() + std::chrono::seconds(120);
    while (!fs::exists(shot / "render" / "frame_0002.png") && Clock::now() < deadline)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_TRUE(fs::exists(shot / "render" / "frame_0002.png"))
        << read_text_file(dir / "run.log.err");
    shot_run.signal(SIGSTOP);

    const HttpReply page = http_get(port, "/");
    EXPECT_EQ(page.code, 200);
    EXPECT_NE(page.type.find("text/html"), std::string::npos);
    const Json status = Json::parse(http_get(port, "/status.json").body);
    EXPECT_EQ(status["name"], "tiny");
    EXPECT_EQ(status["frames"], 30);
    EXPECT_GE(status["newest_frame"].get<int>(), 1);
    EXPECT_EQ(status["stages"].size(), 3u);
    const HttpReply frame = http_get(port, "/frame/1.png");
    ASSERT_EQ(frame.code, 200);
    EXPECT_EQ(frame.type, "image/png");
    EXPECT_EQ(frame.body, read_text_file(shot / "render" / "frame_0001.png"));
    EXPECT_EQ(http_get(port, "/sheet.png").type, "image/png");
    EXPECT_NE(http_get(port, "/plots").body.find("<svg"), std::string::npos);
    // Nothing outside the shot's frames can be asked for.
    EXPECT_EQ(http_get(port, "/frame/..%2F..%2Fmanifest.json.png").code, 404);
    EXPECT_EQ(http_get(port, "/frame/999.png").code, 404);
    EXPECT_EQ(http_get(port, "/manifest.json").code, 404);

    if (have("chromium")) {
        // The page loads while the shot is held, and the shot goes on three seconds later.
        // After the page has asked for a newer frame a dozen times (headless Chromium's
        // virtual time stands still while a request waits for one, two seconds at most), it
        // shows a frame that was not there when it loaded.
        const auto dom = dir / "dom.html";
        const std::string cmd =
            "chromium --headless --no-sandbox --disable-gpu "
            "--virtual-time-budget=3000 "
            "--dump-dom http://127.0.0.1:" +
            std::to_string(port) + "/ >" + dom.string() + " 2>" + dom.string() + ".log";
        int browser = -1;
        std::thread chromium([&] { browser = std::system(cmd.c_str()); });
        std::this_thread::sleep_for(std::chrono::seconds(3));
        shot_run.signal(SIGCONT);
        chromium.join();
        ASSERT_EQ(browser, 0) << read_text_file(dom.string() + ".log");
        const std::string out = read_text_file(dom);
        std::smatch first, newest;
        ASSERT_TRUE(std::regex_search(out, first, std::regex("data-first-frame=\"(\\d+)\"")))
            << out;
        ASSERT_TRUE(std::regex_search(out, newest, std::regex("data-newest-frame=\"(\\d+)\"")))
            << out;
        EXPECT_GT(std::stoi(newest[1].str()), std::stoi(first[1].str())) << out;
        EXPECT_NE(out.find("src=\"frame/" + newest[1].str() + ".png\""), std::string::npos);
    }
    // The shot stopped (as Ctrl-C does), or ended: the page says nobody writes it any more.
    shot_run.signal(SIGCONT);
    shot_run.signal(SIGTERM);
    const int code = shot_run.wait();
    EXPECT_TRUE(code == 130 || code == 0) << code << read_text_file(dir / "run.log.err");
    EXPECT_EQ(Json::parse(http_get(port, "/status.json").body)["writing"], "");
    server.signal(SIGTERM);
    EXPECT_EQ(server.wait(), 0) << read_text_file(dir / "serve.log.err");
}

TEST(Serve, AnAddressInUseIsOneLineNamingIt) {
    const auto dir = temp_dir("serve_busy");
    Child first({"tide", "serve", dir.string(), "--port", "0"}, dir / "a.log");
    const int port = served_port(dir / "a.log");
    ASSERT_GT(port, 0);
    Result second = run("tide", "serve " + dir.string() + " --port " + std::to_string(port), false);
    EXPECT_EQ(second.code, 3) << second.err;
    EXPECT_NE(second.err.find("127.0.0.1:" + std::to_string(port)), std::string::npos)
        << second.err;
    EXPECT_EQ(std::count(second.err.begin(), second.err.end(), '\n'), 1) << second.err;
    first.signal(SIGTERM);
    EXPECT_EQ(first.wait(), 0);
}

}  // namespace
}  // namespace tide::pipelines
