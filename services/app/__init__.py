"""feeding-app: the web page for the person and the caregiver (docs/app.md)."""
