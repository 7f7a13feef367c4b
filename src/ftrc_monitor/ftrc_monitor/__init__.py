"""ftrc_monitor: see the package description in package.xml."""
