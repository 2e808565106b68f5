// The App's socket-free parts below the router: the workspace store (atomic, schema-versioned
// records that survive kill -9), request-target decoding and static-file resolution, the event hub.

#include "../../server/src/router.h"
#include "../../server/src/workspace.h"
#include "fdtune/engine/codecs.h"
#include "fdtune/server/events.h"

#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <random>
#include <stdexcept>
#include <thread>

namespace fdtune::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

fs::path temp_dir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("fdtune_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

void write_text(const fs::path& file, const std::string& text) {
  std::ofstream out(file, std::ios::binary);
  out << text;
}

TEST(AppStore, RecordsRoundTripAndAreListedAfterReopen) {
  const fs::path dir = temp_dir("store_roundtrip");
  {
    Workspace ws(dir);
    EXPECT_TRUE(ws.was_empty());
    ws.put("specs", "b", {{"value", 2}});
    ws.put("specs", "a", {{"value", 1}});
    ws.put("jobs", "j1", {{"state", "running"}});
    EXPECT_EQ(ws.get("specs", "a")->at("value"), 1);
    EXPECT_FALSE(ws.get("specs", "zz"));
    ws.put("specs", "a", {{"value", 3}});
  }
  Workspace again(dir);
  EXPECT_FALSE(again.was_empty());
  const auto specs = again.list("specs");
  ASSERT_EQ(specs.size(), 2u);
  EXPECT_EQ(specs[0].first, "a");
  EXPECT_EQ(specs[0].second->at("value"), 3);
  EXPECT_EQ(specs[1].second->at("value"), 2);
  EXPECT_TRUE(again.damaged().empty());
  EXPECT_TRUE(again.remove("specs", "a"));
  EXPECT_FALSE(again.remove("specs", "a"));
  EXPECT_FALSE(fs::exists(dir / "specs" / "a.json"));
  // The file is the schema-versioned envelope.
  const json envelope = parse_json(read_file((dir / "specs" / "b.json").string()));
  EXPECT_EQ(envelope.at("schema"), kRecordSchema);
  EXPECT_EQ(envelope.at("kind"), "specs");
  EXPECT_EQ(envelope.at("id"), "b");
  fs::remove_all(dir);
}

TEST(AppStore, DamagedAndNewerFilesAreListedWithTheirReasonAndDoNotStopTheOpen) {
  const fs::path dir = temp_dir("store_damaged");
  {
    Workspace ws(dir);
    ws.put("frfs", "good", {{"x", 1}});
  }
  write_text(dir / "frfs" / "empty.json", "");
  write_text(dir / "frfs" / "torn.json", R"({"schema":"fdtune.workspace_record/1","kind":"frfs","id":"torn","data":{"x":)");
  write_text(dir / "frfs" / "newer.json", R"({"schema":"fdtune.workspace_record/2","kind":"frfs","id":"newer","data":{}})");
  write_text(dir / "frfs" / "other.json", R"({"schema":"something/1"})");
  write_text(dir / "frfs" / "good.json.tmp-1-2-3", "partial");
  Workspace ws(dir);
  EXPECT_TRUE(ws.get("frfs", "good"));
  EXPECT_FALSE(fs::exists(dir / "frfs" / "good.json.tmp-1-2-3")) << "leftover temp files are removed";
  const auto damaged = ws.damaged("frfs");
  ASSERT_EQ(damaged.size(), 4u);
  std::map<std::string, std::string> reason;
  for (const auto& d : damaged) reason[fs::path(d.file).filename().string()] = d.reason;
  EXPECT_NE(reason["empty.json"].find("empty"), std::string::npos) << reason["empty.json"];
  EXPECT_NE(reason["torn.json"].find("damaged: "), std::string::npos) << reason["torn.json"];
  EXPECT_NE(reason["newer.json"].find("newer than this server"), std::string::npos) << reason["newer.json"];
  EXPECT_NE(reason["newer.json"].find("fdtune.workspace_record/2"), std::string::npos);
  EXPECT_NE(reason["other.json"].find("something/1"), std::string::npos) << reason["other.json"];
  fs::remove_all(dir);
}

TEST(AppStore, InvalidIdsAreRefused) {
  EXPECT_TRUE(Workspace::valid_id("20261223-101010-abc123"));
  for (const char* id : {"", ".hidden", "../x", "a/b", "a\\b", "a b", "x\n"}) EXPECT_FALSE(Workspace::valid_id(id)) << id;
  const fs::path dir = temp_dir("store_ids");
  Workspace ws(dir);
  EXPECT_THROW(ws.put("specs", "../escape", {{"x", 1}}), std::invalid_argument);
  EXPECT_FALSE(fs::exists(dir / "escape.json"));
  fs::remove_all(dir);
}

// 200 saves, each interrupted by SIGKILL at a seeded random moment: after every kill the reopened
// store lists every file as one complete version (the old or a newer one), never torn or empty.
TEST(AppStore, SavesInterruptedByKillNineLeaveTheOldOrTheNewVersion) {
  const fs::path dir = temp_dir("store_kill");
  const std::vector<std::string> ids{"r0", "r1", "r2"};
  // A version's payload is derived from its number, so a torn mix of two versions is detectable.
  const auto record = [](long version) {
    std::string payload(20000 + (version % 7) * 3000, 'a' + static_cast<char>(version % 26));
    return json{{"version", version}, {"payload", payload}};
  };
  const auto consistent = [&](const json& data) {
    return data.contains("version") && data == record(data.at("version").get<long>());
  };
  {
    Workspace ws(dir);
    for (const auto& id : ids) ws.put("runs", id, record(0));
  }
  std::map<std::string, long> last{{"r0", 0}, {"r1", 0}, {"r2", 0}};
  std::mt19937 rng(20261223);
  std::uniform_int_distribution<int> delay_us(0, 40000);
  long next_version = 1;
  int changed = 0;
  for (int round = 0; round < 200; ++round) {
    const long first = next_version;
    const pid_t child = ::fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      Workspace ws(dir);
      for (long v = first;; ++v) ws.put("runs", ids[static_cast<std::size_t>(v) % ids.size()], record(v));
    }
    std::this_thread::sleep_for(std::chrono::microseconds(delay_us(rng)));
    ::kill(child, SIGKILL);
    int status = 0;
    ::waitpid(child, &status, 0);
    ASSERT_TRUE(WIFSIGNALED(status));
    Workspace ws(dir);
    ASSERT_TRUE(ws.damaged().empty()) << "round " << round << ": " << ws.damaged().front().file << ": "
                                      << ws.damaged().front().reason;
    for (const auto& id : ids) {
      const auto data = ws.get("runs", id);
      ASSERT_TRUE(data) << "round " << round << ": " << id << " lost";
      ASSERT_TRUE(consistent(*data)) << "round " << round << ": " << id << " torn";
      const long v = data->at("version");
      ASSERT_GE(v, last[id]) << "round " << round << ": " << id << " went back to an older version";
      if (v > last[id]) ++changed;
      last[id] = v;
      next_version = std::max(next_version, v + 1);
    }
    next_version += 3;  // never rewrite a version number a killed child may have started
    for (const auto& entry : fs::directory_iterator(dir / "runs"))
      ASSERT_EQ(entry.path().filename().string().find(".tmp-"), std::string::npos) << "temp file left after reopen";
  }
  EXPECT_GT(changed, 20) << "the kills should land after some saves completed";
  fs::remove_all(dir);
}

TEST(AppRouter, PercentDecodingHappensOnceBeforeTheTraversalCheck) {
  EXPECT_EQ(parse_target("/a%20b?x=1+2&y=%2F").path, "/a b");
  EXPECT_EQ(parse_target("/a?x=1+2&y=%2F").query.at("x"), "1 2");
  EXPECT_EQ(parse_target("/a?x=1+2&y=%2F").query.at("y"), "/");
  EXPECT_EQ(parse_target("/%2e%2e/x").path, "/../x");
  EXPECT_EQ(parse_target("/%252e%252e/x").path, "/%2e%2e/x");
  EXPECT_THROW(parse_target("/a%zz"), std::invalid_argument);
  EXPECT_THROW(parse_target("/a%2"), std::invalid_argument);
  EXPECT_THROW(parse_target("/a%00b"), std::invalid_argument);
  EXPECT_THROW(parse_target(std::string("/a\0b", 4)), std::invalid_argument);
  EXPECT_THROW(parse_target("http://evil/x"), std::invalid_argument);
  EXPECT_THROW(parse_target("etc/passwd"), std::invalid_argument);
}

TEST(AppRouter, PatternsBindParameters) {
  std::map<std::string, std::string> p;
  EXPECT_TRUE(match_pattern("/api/v1/designs/{id}/controllers/{point}", "/api/v1/designs/d1/controllers/p3", p));
  EXPECT_EQ(p.at("id"), "d1");
  EXPECT_EQ(p.at("point"), "p3");
  EXPECT_TRUE(match_pattern("/api/v1/frfs", "/api/v1/frfs/", p));
  EXPECT_FALSE(match_pattern("/api/v1/frfs/{id}", "/api/v1/frfs/", p));
  EXPECT_FALSE(match_pattern("/api/v1/frfs/{id}", "/api/v1/frfs/a/b", p));
}

TEST(AppRouter, StaticFilesStayInsideTheWebRoot) {
  const fs::path dir = temp_dir("static");
  fs::create_directories(dir / "web" / "js");
  write_text(dir / "web" / "index.html", "<html></html>");
  write_text(dir / "web" / "js" / "app.js", "x");
  write_text(dir / "secret.txt", "secret");
  fs::create_symlink(dir / "secret.txt", dir / "web" / "link.txt");
  const fs::path root = dir / "web";
  EXPECT_EQ(static_file(root, "/")->filename(), "index.html");
  EXPECT_EQ(static_file(root, "/js/app.js")->filename(), "app.js");
  EXPECT_FALSE(static_file(root, "/missing.js"));
  EXPECT_FALSE(static_file(root, "/%2e%2e/secret.txt")) << "a double-encoded dot-dot is a literal name";
  for (const std::string bad : {"/../secret.txt", "/js/../../secret.txt", "/./index.html", "/..\\secret.txt", "//etc/passwd"})
    EXPECT_THROW(static_file(root, bad), std::invalid_argument) << bad;
  EXPECT_THROW(static_file(root, "/link.txt"), std::invalid_argument) << "a symlink out of the root";
  EXPECT_EQ(content_type_for("a.html"), "text/html; charset=utf-8");
  EXPECT_EQ(content_type_for("a.JS"), "text/javascript; charset=utf-8");
  EXPECT_EQ(content_type_for("a.css"), "text/css; charset=utf-8");
  EXPECT_EQ(content_type_for("a.svg"), "image/svg+xml");
  EXPECT_EQ(content_type_for("a.bin"), "application/octet-stream");
  fs::remove_all(dir);
}

TEST(AppEvents, TopicsFilterDeliveryAndTheEventGetsItsTopic) {
  EventHub hub;
  std::vector<std::string> a, b;
  const int ia = hub.subscribe([&](std::shared_ptr<const std::string> s) { a.push_back(*s); });
  const int ib = hub.subscribe([&](std::shared_ptr<const std::string> s) { b.push_back(*s); });
  hub.publish("jobs", R"({"type":"x"})");
  EXPECT_TRUE(a.empty()) << "nothing before topics are set";
  hub.set_topics(ia, {"jobs"});
  hub.set_topics(ib, {"job:7", "resources"});
  hub.publish("job:7", R"({"type":"progress"})");
  hub.publish("job:8", R"({"type":"progress"})");
  hub.publish("resources", R"({})");
  ASSERT_EQ(a.size(), 2u);
  ASSERT_EQ(b.size(), 2u);
  EXPECT_EQ(json::parse(a[0]), json::parse(R"({"topic":"job:7","type":"progress"})"));
  EXPECT_EQ(json::parse(b[1]), json::parse(R"({"topic":"resources"})"));
  hub.add_topic(ib, "*");
  EXPECT_EQ(hub.topics(ib).size(), 3u);
  hub.publish("design:3", R"({"type":"retune"})");
  EXPECT_EQ(b.size(), 3u);
  hub.unsubscribe(ia);
  hub.publish("jobs", R"({"type":"x"})");
  EXPECT_EQ(a.size(), 2u);
}

TEST(AppJson, NestingDepthIsCappedWithoutRecursion) {
  const std::string deep = std::string(100000, '[') + std::string(100000, ']');
  try {
    parse_json(deep, "body", 64);
    FAIL() << "accepted depth 100000";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("nesting deeper than 64"), std::string::npos) << e.what();
  }
  const std::string objects = [] {
    std::string s;
    for (int i = 0; i < 100000; ++i) s += "{\"a\":";
    return s + "1" + std::string(100000, '}');
  }();
  EXPECT_THROW(parse_json(objects, "body", 64), std::invalid_argument);
  EXPECT_NO_THROW(parse_json(std::string(64, '[') + std::string(64, ']'), "body", 64));
  EXPECT_THROW(parse_json(std::string(65, '[') + std::string(65, ']'), "body", 64), std::invalid_argument);
}

}  // namespace
}  // namespace fdtune::server
