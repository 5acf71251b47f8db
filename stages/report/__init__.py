"""The report's sections: stages/pipeline/report.py assembles them into reports/index.html;
inputs reads what the page shows, one module per part of the page.
"""
