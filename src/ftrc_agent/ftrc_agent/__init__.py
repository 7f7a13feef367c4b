"""ftrc_agent: see the package description in package.xml."""
