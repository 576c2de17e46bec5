"""A lab's record of its runs (issue 29): tags and notes, read-only sharing, the content hash.

- `jobs.note`, `studies.note`: free text of the owner's.
- `job_tags`, `study_tags`: one row per tag (a table, not a JSON list, so that `?tag=` is an
  indexed lookup on SQLite and PostgreSQL alike); they go with their job or study.
- `job_shares`, `study_shares`: the users a job or study is shared with (read-only), and
  `shared_everyone` on each: shared with every user of the server.
- `jobs.content_hash`: sha256 of the canonical filled document and the engine commit
  (content_hash.py); indexed, as every submission looks it up. Null for older jobs: they
  never match, so they are never answered for a new submission.
- Jobs older than 0003 kept no filled document; they get the schema's defaults here (as
  branch.filled_document fills them), so that a `where` query finds their defaults too.

Revision ID: 0006
Revises: 0007 (issue 30's restitution profile landed first in the working tree; 0006 chains
after it, as that revision's note asks of whichever lands second)
Create Date: 2026-12-30
"""
import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0007"
branch_labels = None
depends_on = None


def _backfill_filled_documents() -> None:
    from frazil_api import job_schema_path

    from frazil_service.jobdoc import with_defaults
    conn = op.get_bind()
    jobs = sa.table("jobs", sa.column("id", sa.String), sa.column("document", sa.JSON),
                    sa.column("filled_document", sa.JSON))
    rows = conn.execute(sa.select(jobs.c.id, jobs.c.document).where(jobs.c.filled_document.is_(None))).all()
    for job_id, doc in rows:
        if isinstance(doc, dict):
            conn.execute(jobs.update().where(jobs.c.id == job_id)
                         .values(filled_document=with_defaults(doc, str(job_schema_path()))))


def upgrade() -> None:
    with op.batch_alter_table("jobs") as t:
        t.add_column(sa.Column("note", sa.Text, nullable=False, server_default=""))
        t.add_column(sa.Column("content_hash", sa.String(64), nullable=True))
        t.add_column(sa.Column("shared_everyone", sa.Boolean, nullable=False, server_default=sa.false()))
    op.create_index("ix_jobs_content_hash", "jobs", ["content_hash"])
    with op.batch_alter_table("studies") as t:
        t.add_column(sa.Column("note", sa.Text, nullable=False, server_default=""))
        t.add_column(sa.Column("shared_everyone", sa.Boolean, nullable=False, server_default=sa.false()))
    for kind, parent, width in (("job", "jobs", 140), ("study", "studies", 64)):
        op.create_table(
            f"{kind}_tags",
            sa.Column(f"{kind}_id", sa.String(width), sa.ForeignKey(f"{parent}.id", ondelete="CASCADE"),
                      primary_key=True),
            sa.Column("tag", sa.String(64), primary_key=True),
        )
        op.create_index(f"ix_{kind}_tags_tag", f"{kind}_tags", ["tag", f"{kind}_id"])
        op.create_table(
            f"{kind}_shares",
            sa.Column(f"{kind}_id", sa.String(width), sa.ForeignKey(f"{parent}.id", ondelete="CASCADE"),
                      primary_key=True),
            sa.Column("user_id", sa.Integer, sa.ForeignKey("users.id", ondelete="CASCADE"), primary_key=True),
        )
        op.create_index(f"ix_{kind}_shares_user", f"{kind}_shares", ["user_id", f"{kind}_id"])
    _backfill_filled_documents()


def downgrade() -> None:
    for kind in ("study", "job"):
        op.drop_index(f"ix_{kind}_shares_user", f"{kind}_shares")
        op.drop_table(f"{kind}_shares")
        op.drop_index(f"ix_{kind}_tags_tag", f"{kind}_tags")
        op.drop_table(f"{kind}_tags")
    with op.batch_alter_table("studies") as t:
        t.drop_column("shared_everyone")
        t.drop_column("note")
    op.drop_index("ix_jobs_content_hash", "jobs")
    with op.batch_alter_table("jobs") as t:
        t.drop_column("shared_everyone")
        t.drop_column("content_hash")
        t.drop_column("note")
