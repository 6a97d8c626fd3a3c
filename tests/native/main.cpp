// The one doctest runner for every native unit test in this folder.
//
// Besides doctest's own reporters it has "pio" (--reporters=pio, used by `pio test -e native`):
// one block per test case in the layout PlatformIO's doctest reader parses (divider, source,
// name, the failed assertions), so PlatformIO counts every case without doctest's --success
// printing each of the run's assertions.
#define DOCTEST_CONFIG_IMPLEMENT_WITH_MAIN
#include <doctest/doctest.h>

#include <cstdio>
#include <string>

namespace {

class PioReporter : public doctest::IReporter {
 public:
  explicit PioReporter(const doctest::ContextOptions& /*options*/) {}

  void report_query(const doctest::QueryData& /*data*/) override {}
  void test_run_start() override {}
  void test_run_end(const doctest::TestRunStats& stats) override {
    print_divider();  // closes the last case for the reader
    std::printf("[doctest] test cases: %u | %u passed | %u failed\n", stats.numTestCasesPassingFilters,
                stats.numTestCasesPassingFilters - stats.numTestCasesFailed, stats.numTestCasesFailed);
    std::printf("[doctest] assertions: %d | %d failed\n", stats.numAsserts, stats.numAssertsFailed);
    std::printf("[doctest] Status: %s\n", stats.numTestCasesFailed == 0 ? "SUCCESS!" : "FAILURE!");
    std::fflush(stdout);
  }
  void test_case_start(const doctest::TestCaseData& data) override {
    current_ = &data;
    failures_.clear();
  }
  void test_case_reenter(const doctest::TestCaseData& /*data*/) override {}
  void test_case_end(const doctest::CurrentTestCaseStats& stats) override {
    print_divider();
    std::printf("%s:%d:\n", current_->m_file.c_str(), current_->m_line);
    if (current_->m_test_suite && current_->m_test_suite[0]) std::printf("TEST SUITE: %s\n", current_->m_test_suite);
    std::printf("TEST CASE:  %s\n\n", current_->m_name);
    if (stats.failure_flags != 0 && failures_.empty())
      failures_ = std::string(current_->m_file.c_str()) + ":" + std::to_string(current_->m_line) +
                  ": ERROR: the test case failed (" + std::to_string(stats.failure_flags) + ")\n";
    std::fputs(failures_.c_str(), stdout);
  }
  void test_case_exception(const doctest::TestCaseException& e) override {
    failures_ += std::string(current_->m_file.c_str()) + ":" + std::to_string(current_->m_line) +
                 ": ERROR: exception thrown: " + e.error_string.c_str() + "\n";
  }
  void subcase_start(const doctest::SubcaseSignature& /*signature*/) override {}
  void subcase_end() override {}
  void log_assert(const doctest::AssertData& a) override {
    if (!a.m_failed) return;
    failures_ += std::string(a.m_file) + ":" + std::to_string(a.m_line) + ": " +
                 ((a.m_at & doctest::assertType::is_warn) ? "WARNING: " : "ERROR: ") +
                 doctest::assertString(a.m_at) + "( " + a.m_expr + " ) is NOT correct! values: " +
                 a.m_decomp.c_str() + "\n";
  }
  void log_message(const doctest::MessageData& /*data*/) override {}
  void test_case_skipped(const doctest::TestCaseData& /*data*/) override {}

 private:
  static void print_divider() {
    std::puts("===============================================================================");
  }

  const doctest::TestCaseData* current_ = nullptr;
  std::string failures_;
};

}  // namespace

REGISTER_REPORTER("pio", 1, PioReporter);
