//! The clinic HTTP JSON API and web page served by the gateway.
