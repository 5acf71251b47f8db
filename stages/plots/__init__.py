"""Static SVG figures for the HTML report: pure functions from numbers to markup, no network."""
