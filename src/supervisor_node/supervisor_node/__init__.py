"""The command supervisor: the one publisher of /engine/command (docs/design.md, "Command
supervisor")."""
