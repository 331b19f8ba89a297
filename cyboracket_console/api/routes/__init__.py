"""One APIRouter per route file."""
