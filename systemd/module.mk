# systemd/: unit, udev rules, sysusers and tmpfiles snippets (install rules).
