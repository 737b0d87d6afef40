//! Session and participant reports (JSON and HTML with plots), built from records.
