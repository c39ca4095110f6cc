"""Views: figures (matplotlib) and, for sessions, the rerun viewer. Views compute nothing;
they draw results the other layers produced."""
