# micbench CI: install as the README says, test, regenerate the result tables, gate on the baseline.
name: ci

on:
  push:
  pull_request:

jobs:
  test-report-gate:
    runs-on: ubuntu-latest
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install and test (the README's test command)
        run: python3 -m venv .venv && .venv/bin/pip install -q -e '.[test,robots]' && .venv/bin/python -m pytest -q
      - name: Regenerate the committed tables (micbench report)
        run: .venv/bin/micbench report
      - name: Tables unchanged by the report (else commit them with the change)
        run: git diff --stat --exit-code results/ || echo "::warning::micbench report changed results/; commit the new tables"
      - name: Regression gate (micbench check)
        run: .venv/bin/micbench check results/baseline.json --out check.md
      - name: Job summary
        if: always()
        run: |
          {
            echo "## Regression gate"; cat check.md 2>/dev/null || echo "(gate did not run)"
            echo; echo "## Reproduction of the paper's Figure 4"; tail -n +5 results/reproduction.md
            echo; cat results/summary.md
            echo; cat results/stability.md
          } >> "$GITHUB_STEP_SUMMARY"
      - name: Figures and CSVs
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: micbench-results
          path: |
            results/**/*.csv
            results/**/*.png
            results/**/*.md
            check.md
