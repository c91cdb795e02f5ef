"""Opens a `vigil reproduce` report in a real headless browser (Chromium through Selenium) and
checks what a reader sees: no console errors, every image decoded (naturalWidth > 0), and the
three tables present. Usage: check_report.py REPORT/index.html; prints a JSON summary."""

import json
import pathlib
import sys

from selenium import webdriver
from selenium.webdriver.chrome.options import Options
from selenium.webdriver.chrome.service import Service


def main() -> None:
    page = pathlib.Path(sys.argv[1]).resolve()
    options = Options()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)
    try:
        driver.get(page.as_uri())
        widths = driver.execute_script(
            "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth]);"
        )
        tables = driver.execute_script(
            "return Array.from(document.querySelectorAll('table')).map(t => [t.id, t.rows.length]);"
        )
        errors = [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]
    finally:
        driver.quit()
    broken = [src for src, complete, width in widths if not complete or width <= 0]
    ids = {t[0]: t[1] for t in tables}
    missing = [t for t in ("table-table1", "table-table2", "table-table3") if ids.get(t, 0) < 2]
    print(json.dumps({"images": len(widths), "tables": ids, "errors": errors}))
    if errors or broken or missing or not widths:
        sys.exit(f"console errors {errors}, broken images {broken}, missing tables {missing}")


if __name__ == "__main__":
    main()
