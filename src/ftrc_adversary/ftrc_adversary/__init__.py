"""ftrc_adversary: see the package description in package.xml."""
