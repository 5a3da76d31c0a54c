// corerl labeling page: shows the first unanswered question of the open session and posts each answer.
"use strict";

const token = window.CORERL_TOKEN;
const api = (path) => `${path}?token=${encodeURIComponent(token)}`;
const media = (name) => api(`/media/${name}`);
const $ = (id) => document.getElementById(id);
let shown = null; // id of the question on screen
let touched = false; // whether any slider was moved for it

async function refresh() {
  try {
    const response = await fetch(api("/api/state"));
    render(await response.json());
  } catch (err) {
    $("queue").textContent = "the run is not answering (finished or stopped?)";
  }
}

function render(state) {
  const info = state.info;
  $("title").textContent = `corerl: ${info.title} (${info.task})`;
  $("description").textContent = `Task: ${info.description}`;
  if (!$("start").src) {
    $("start").src = media(info.start);
    $("goal").src = media(info.goal);
  }
  const item = state.item;
  if (state.status === "open" && item) {
    $("queue").textContent = `session ${state.session}: question ${state.answered + 1} of ${state.total}, ` +
      `${state.left} left`;
    $("idle").textContent = "";
    if (shown !== item.id) showItem(item, info);
  } else {
    shown = null;
    $("question").hidden = true;
    const why = {
      paused: "The run is paused (the session timed out). Resume it to answer the rest.",
      done: "The run is finished. Thank you!",
    }[state.status] || "No questions right now: the run is training. This page moves on by itself.";
    $("queue").textContent = state.session ? `session ${state.session}: all answered` : "waiting for the run";
    $("idle").textContent = why;
  }
}

function showItem(item, info) {
  shown = item.id;
  touched = false;
  $("error").textContent = "";
  $("question").hidden = false;
  $("question").dataset.id = item.id;
  const rating = item.kind === "rating";
  $("prompt").textContent = rating
    ? "How well does this frame show the task being done?"
    : "Which clip shows more progress towards the goal? (no preference: both equally far, or both not started)";
  $("clip-b").hidden = rating;
  for (const side of rating ? ["a"] : ["a", "b"]) {
    const box = document.querySelector(`#clip-${side} .media`);
    box.replaceChildren(item.kind === "pair" ? video(item.media[side], side) : image(item.media[side], side));
    const frames = document.querySelector(`#clip-${side} .frames`);
    frames.replaceChildren(...(item.frames[side] || []).map((name, k) => slider(name, side, k)));
  }
  $("clip-a").querySelector("h2").textContent = rating ? "Frame" : "Left";
  $("scores-note").hidden = item.kind !== "pair";
  const buttons = rating
    ? info.ratings.map((word, k) => button(`answer-rating-${k}`, word, { choice: "rating", rating: k }))
    : [
        button("answer-left", "Left is better", { choice: "left" }, true),
        button("answer-right", "Right is better", { choice: "right" }, true),
        button("answer-equal", "No preference", { choice: "equal" }),
      ];
  buttons.push(button("answer-skip", "Skip", { choice: "skip" }));
  $("buttons").replaceChildren(...buttons);
}

function video(name, side) {
  const v = document.createElement("video");
  Object.assign(v, { src: media(name), autoplay: true, loop: true, muted: true, controls: true, id: `video-${side}` });
  v.playsInline = true;
  return v;
}

function image(name, side) {
  const img = document.createElement("img");
  Object.assign(img, { src: media(name), id: `image-${side}`, alt: `${side === "a" ? "left" : "right"} image` });
  return img;
}

function slider(name, side, k) {
  const box = document.createElement("label");
  box.className = "frame";
  const img = document.createElement("img");
  img.src = media(name);
  img.alt = `frame ${k + 1}`;
  const input = document.createElement("input");
  Object.assign(input, { type: "range", min: "0", max: "1", step: "0.1", value: "0", id: `score-${side}-${k}` });
  const value = document.createElement("span");
  value.textContent = "-";
  input.addEventListener("input", () => {
    touched = true;
    value.textContent = input.value;
  });
  box.append(img, input, value);
  return box;
}

function button(id, text, answer, main = false) {
  const b = document.createElement("button");
  Object.assign(b, { id, textContent: text, className: main ? "main" : "" });
  b.addEventListener("click", () => send(answer));
  return b;
}

function scores(frames) {
  const read = (side) => [...Array(frames).keys()].map((k) => Number($(`score-${side}-${k}`).value));
  return [read("a"), read("b")];
}

async function send(answer) {
  const body = { id: shown, ...answer };
  const frames = document.querySelectorAll("#clip-a .frames input").length;
  if (touched && frames && answer.choice !== "skip") body.scores = scores(frames);
  for (const b of document.querySelectorAll("#buttons button")) b.disabled = true;
  const response = await fetch(api("/api/answer"), {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(body),
  });
  const state = await response.json();
  if (!response.ok) {
    $("error").textContent = state.error;
    for (const b of document.querySelectorAll("#buttons button")) b.disabled = false;
    return;
  }
  render(state);
}

document.addEventListener("keydown", (event) => {
  const keys = { ArrowLeft: "answer-left", ArrowRight: "answer-right", ArrowDown: "answer-equal", s: "answer-skip" };
  const target = keys[event.key] && $(keys[event.key]);
  if (target && !target.disabled && event.target.tagName !== "INPUT") target.click();
});

refresh();
setInterval(refresh, 1000);
