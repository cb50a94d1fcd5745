// The admin's users view: create users, change a role, disable and enable, reset a password.
import { get, post, request } from "./api.js";
import { $, say, refusal, el } from "./ui.js";

const ROLES = ["viewer", "operator", "admin"];

async function change(action, fn) {
  try {
    const result = await fn();
    await loadUsers();
    return result;
  } catch (error) {
    refusal(action, error);
    await loadUsers();
    return undefined;
  }
}

function userRow(user) {
  const role = el("select", { "aria-label": `Role of ${user.username}` }, ...ROLES.map((r) => new Option(r, r, false, r === user.role)));
  role.onchange = () => change(`Role of ${user.username}`, async () => {
    await request("PATCH", `/users/${user.id}`, { role: role.value });
    say(`${user.username} is now ${role.value}`);
  });
  const toggle = el("button", { type: "button" }, user.disabled ? "Enable" : "Disable");
  toggle.onclick = () => change(`${toggle.textContent} ${user.username}`, async () => {
    await request("PATCH", `/users/${user.id}`, { disabled: !user.disabled });
    say(`${user.username} ${user.disabled ? "enabled" : "disabled (their sessions and tokens are revoked)"}`);
  });
  const reset = el("button", { type: "button" }, "Reset password");
  reset.onclick = () => change(`Reset password of ${user.username}`, async () => {
    const { password } = await post(`/users/${user.id}/password-reset`);
    say(`New password of ${user.username} (shown once; they must change it at login): ${password}`);
  });
  const row = el("tr", { "data-disabled": String(user.disabled) },
    el("td", {}, user.username),
    el("td", {}, role),
    el("td", {}, user.disabled ? "disabled" : user.must_change_password ? "must change password" : "active"),
    el("td", {}, el("div", { class: "group" }, toggle, reset)));
  return row;
}

export async function loadUsers() {
  try {
    const users = await get("/users");
    $("users-table").tBodies[0].replaceChildren(...users.map(userRow));
  } catch (error) {
    refusal("Users", error);
  }
}

export function wireUsers() {
  $("user-create").addEventListener("submit", (event) => {
    event.preventDefault();
    const username = $("user-create-name").value;
    change("Create user", async () => {
      const made = await post("/users", { username, password: $("user-create-password").value, role: $("user-create-role").value });
      $("user-create").reset();
      say(`Created ${made.role} ${made.username}`);
    });
  });
}
